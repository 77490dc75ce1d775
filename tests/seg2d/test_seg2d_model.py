"""Model parts and the whole model: parameter layout, backbone weights, forward/backward, gradient routing."""
from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from helpers_seg2d import scene, tiny_model
from seg2d.backbone import ResNetBackbone, load_torchvision_state_dict
from seg2d.dynamic_mask_head import DynamicMaskHead, dynamic_param_layout
from seg2d.fpn import FPN
from seg2d.layers import upsample_cells


def test_dynamic_mask_head_has_169_parameters():
    weights, biases = dynamic_param_layout(8, 8, 3)
    assert weights == [80, 64, 8] and biases == [8, 8, 1]
    assert DynamicMaskHead(8, 8, 3).num_params == 169
    assert tiny_model().fcos.controller.out_channels == 169


def test_dynamic_mask_head_equals_explicit_1x1_convs():
    torch.manual_seed(0)
    head = DynamicMaskHead(8, 8, 3, sizes_of_interest=(64.0, 128.0, 256.0))
    feats = torch.randn(2, 8, 5, 6)
    params = torch.randn(3, 169)
    im_inds = torch.tensor([0, 1, 1])
    locs = torch.tensor([[12.0, 20.0], [36.0, 4.0], [44.0, 28.0]])
    levels = torch.tensor([0, 1, 2])
    out = head(feats, im_inds, locs, levels, params)
    assert out.shape == (3, 1, 10, 12)
    ys, xs = torch.meshgrid(torch.arange(5) * 8.0 + 4, torch.arange(6) * 8.0 + 4, indexing="ij")
    for p in range(3):
        soi = [64.0, 128.0, 256.0][int(levels[p])]
        rel = torch.stack([(locs[p, 0] - xs) / soi, (locs[p, 1] - ys) / soi])[None]  # [1, 2, 5, 6]
        x = torch.cat([rel, feats[im_inds[p] : im_inds[p] + 1]], 1)
        w1, w2, w3, b1, b2, b3 = torch.split(params[p], [80, 64, 8, 8, 8, 1])
        x = F.relu(F.conv2d(x, w1.reshape(8, 10, 1, 1), b1))
        x = F.relu(F.conv2d(x, w2.reshape(8, 8, 1, 1), b2))
        x = F.conv2d(x, w3.reshape(1, 8, 1, 1), b3)
        torch.testing.assert_close(out[p : p + 1], upsample_cells(x, 8, 4), rtol=1e-4, atol=1e-5)


def test_upsample_cells_keeps_cells_registered_x4_to_pixels():
    x = torch.zeros(1, 1, 4, 4)
    x[0, 0, 1, 2] = 1.0
    up = upsample_cells(x, 4, 1)
    assert up.shape == (1, 1, 16, 16)
    # input cell (1, 2) lands on output (4 * 1 + 2, 4 * 2 + 2): stride-4 cell k -> pixel 4k + 2
    assert (up[0, 0] == up.max()).nonzero().tolist() == [[6, 10]]
    assert torch.allclose(upsample_cells(torch.full((1, 2, 3, 5), 0.7), 8, 4), torch.full((1, 2, 6, 10), 0.7))


@pytest.mark.parametrize("in_stride,out_stride", [(8, 4), (16, 4), (8, 2), (32, 8), (4, 1)])
def test_upsample_cells_reproduces_a_linear_ramp_on_the_s_half_grid(in_stride, out_stride):
    """Cell j of stride s sits at pixel j*s + s//2. A map whose value is that pixel's x (and y) must come
    out as the output cells' own pixel positions wherever no border clamps: any grid offset (AdelaiDet's
    x2 puts the value of pixel 8j + 2 into stride-4 cell 2j) shows up as a constant error."""
    h, w = 5, 7
    ys = torch.arange(h, dtype=torch.float64) * in_stride + in_stride // 2
    xs = torch.arange(w, dtype=torch.float64) * in_stride + in_stride // 2
    ramp = torch.stack(torch.broadcast_tensors(xs[None, :], ys[:, None]))[None]  # [1, 2, h, w]: (x, y)
    up = upsample_cells(ramp, in_stride, out_stride)
    f = in_stride // out_stride
    ko = torch.arange(h * f, dtype=torch.float64) * out_stride + out_stride // 2
    kx = torch.arange(w * f, dtype=torch.float64) * out_stride + out_stride // 2
    inside_y = (ko >= ys[0]) & (ko <= ys[-1])
    inside_x = (kx >= xs[0]) & (kx <= xs[-1])
    torch.testing.assert_close(up[0, 0][:, inside_x], kx[inside_x].expand(h * f, -1), rtol=0, atol=1e-9)
    torch.testing.assert_close(up[0, 1][inside_y], ko[inside_y, None].expand(-1, w * f), rtol=0, atol=1e-9)


def test_upsample_cells_x2_splits_a_stride8_cell_between_its_two_stride4_cells():
    x = torch.zeros(1, 1, 4, 4)
    x[0, 0, 2, 1] = 1.0  # pixel (8*1 + 4, 8*2 + 4) = (12, 20): midway between stride-4 cells 2 and 3, 4 and 5
    up = upsample_cells(x, 8, 4)[0, 0]
    assert (up == up.max()).nonzero().tolist() == [[4, 2], [4, 3], [5, 2], [5, 3]]
    torch.testing.assert_close(up.sum(), torch.tensor(4.0))  # bilinear weight 0.75 at the four nearest cells


def _torchvision_resnet_keys(depth: int) -> dict[str, tuple[int, ...]]:
    """torchvision's resnet state-dict names and shapes, written out from its published architecture."""
    blocks = {18: [2, 2, 2, 2], 34: [3, 4, 6, 3], 50: [3, 4, 6, 3]}[depth]
    bottleneck = depth == 50
    exp = 4 if bottleneck else 1

    def bn(name, c):
        return {f"{name}.weight": (c,), f"{name}.bias": (c,), f"{name}.running_mean": (c,),
                f"{name}.running_var": (c,), f"{name}.num_batches_tracked": ()}

    keys = {"conv1.weight": (64, 3, 7, 7), **bn("bn1", 64)}
    inplanes = 64
    for li, n in enumerate(blocks):
        planes = 64 * 2**li
        for b in range(n):
            p = f"layer{li + 1}.{b}"
            if bottleneck:
                keys.update({f"{p}.conv1.weight": (planes, inplanes, 1, 1), **bn(f"{p}.bn1", planes),
                             f"{p}.conv2.weight": (planes, planes, 3, 3), **bn(f"{p}.bn2", planes),
                             f"{p}.conv3.weight": (planes * 4, planes, 1, 1), **bn(f"{p}.bn3", planes * 4)})
            else:
                keys.update({f"{p}.conv1.weight": (planes, inplanes, 3, 3), **bn(f"{p}.bn1", planes),
                             f"{p}.conv2.weight": (planes, planes, 3, 3), **bn(f"{p}.bn2", planes)})
            if b == 0 and (li > 0 or bottleneck):
                keys.update({f"{p}.downsample.0.weight": (planes * exp, inplanes, 1, 1),
                             **bn(f"{p}.downsample.1", planes * exp)})
            inplanes = planes * exp
    keys.update({"fc.weight": (1000, 512 * exp), "fc.bias": (1000,)})
    return keys


@pytest.mark.parametrize("depth,norm", [(18, "frozen_bn"), (34, "bn"), (50, "frozen_bn")])
def test_torchvision_state_dict_loads_by_name(depth, norm, tmp_path):
    shapes = _torchvision_resnet_keys(depth)
    if depth == 18:
        assert len(shapes) == 122  # len(torchvision.models.resnet18().state_dict())
    g = torch.Generator().manual_seed(0)
    state = {k: (torch.randn(s, generator=g) if s else torch.tensor(7)) for k, s in shapes.items()}
    path = tmp_path / "resnet.pth"
    torch.save(state, path)
    bb = ResNetBackbone(depth, 64, norm)
    loaded = load_torchvision_state_dict(bb, path)
    assert not any(k.startswith("fc.") for k in loaded)
    own = bb.state_dict()
    for k in ("conv1.weight", "layer2.0.downsample.0.weight", "layer4.1.bn2.running_var", "layer3.0.conv1.weight"):
        assert torch.equal(own[k], state[k])
    assert bb.out_channels["c5"] == 512 * (4 if depth == 50 else 1)


def test_torchvision_loading_rejects_mismatches():
    state = {k: torch.zeros(s) for k, s in _torchvision_resnet_keys(18).items()}
    with pytest.raises(KeyError):
        load_torchvision_state_dict(ResNetBackbone(34, 64, "bn"), state)  # resnet18 weights into a resnet34
    with pytest.raises(ValueError, match="shape mismatch"):
        load_torchvision_state_dict(ResNetBackbone(18, 32, "bn"), state)  # narrower trunk
    with pytest.raises(ValueError, match="BatchNorm"):
        load_torchvision_state_dict(ResNetBackbone(18, 64, "gn"), state)


@pytest.mark.parametrize("top_level", [5, 7])
def test_backbone_and_fpn_shapes(top_level):
    bb = ResNetBackbone(18, 16, "gn")
    fpn = FPN(bb.out_channels, 24, top_level)
    out = fpn(bb(torch.randn(1, 3, 128, 160)))
    assert list(out) == [f"p{i}" for i in range(3, top_level + 1)]
    for i in range(3, top_level + 1):
        assert out[f"p{i}"].shape == (1, 24, -(-128 // 2**i), -(-160 // 2**i))


EXPECTED_LOSSES = {
    "boxinst": set(),
    "boxinst_pla": {"loss_point"},
    "boxinst_gcr_img": {"loss_gcr"},
    "boxinst_gcr_geo": {"loss_gcr"},
    "boxinst_pla_gcr_img": {"loss_point", "loss_gcr"},
    "lwsis": {"loss_point", "loss_gcr"},
}


@pytest.mark.parametrize("variant", list(EXPECTED_LOSSES))
def test_every_variant_trains(variant):
    model = tiny_model(variant)
    _, batch, sizes, targets = scene()
    losses = model(batch, sizes, targets, iteration=2000, generator=torch.Generator().manual_seed(0))
    base = {"loss_fcos_cls", "loss_fcos_loc", "loss_fcos_ctr", "loss_prj", "loss_pairwise"}
    assert set(losses) == base | EXPECTED_LOSSES[variant]
    assert all(torch.isfinite(v) and v.item() >= 0 for v in losses.values())
    assert losses["loss_pairwise"].item() > 0 and losses["loss_prj"].item() > 0
    sum(losses.values()).backward()
    assert all(p.grad is not None for p in model.parameters() if p.requires_grad)


def test_warmups_scale_the_pairwise_point_and_gcr_losses():
    model = tiny_model()
    _, batch, sizes, targets = scene()
    w = model.mask_loss.boxinst.warmup_iters  # the YAML's; PLA and GCR share it
    assert w == model.mask_loss.pla.warmup_iters == model.mask_loss.gcr.warmup_iters and w % 2 == 0
    early = model(batch, sizes, targets, iteration=0, generator=torch.Generator().manual_seed(0))
    half = model(batch, sizes, targets, iteration=w // 2, generator=torch.Generator().manual_seed(0))
    full = model(batch, sizes, targets, iteration=w, generator=torch.Generator().manual_seed(0))
    for k in ("loss_pairwise", "loss_point", "loss_gcr"):
        assert early[k].item() == 0.0
        assert half[k].item() == pytest.approx(0.5 * full[k].item(), rel=1e-5)
    assert early["loss_prj"].item() == pytest.approx(full["loss_prj"].item(), rel=1e-6)


GROUPS = {
    "backbone": lambda m: m.backbone,
    "cls_tower": lambda m: m.fcos.cls_tower,
    "cls": lambda m: m.fcos.cls_logits,
    "box": lambda m: m.fcos.bbox_pred,
    "ctr": lambda m: m.fcos.ctrness,
    "controller": lambda m: m.fcos.controller,
    "mask_branch": lambda m: m.mask_branch,
}
ROUTES = {  # loss -> groups that must receive gradient; every other group must receive none
    "loss_fcos_cls": {"backbone", "cls_tower", "cls"},
    "loss_fcos_loc": {"backbone", "box"},
    "loss_fcos_ctr": {"backbone", "ctr"},
    "loss_prj": {"backbone", "controller", "mask_branch"},
    "loss_pairwise": {"backbone", "controller", "mask_branch"},
    "loss_point": {"backbone", "controller", "mask_branch"},
    "loss_gcr": {"backbone", "controller", "mask_branch"},
}


def test_each_loss_reaches_exactly_the_parameters_it_should():
    model = tiny_model()
    _, batch, sizes, targets = scene()
    losses = model(batch, sizes, targets, iteration=2000, generator=torch.Generator().manual_seed(0))
    params = {g: [p for p in f(model).parameters() if p.requires_grad] for g, f in GROUPS.items()}
    for name, should in ROUTES.items():
        for group, ps in params.items():
            grads = torch.autograd.grad(losses[name], ps, retain_graph=True, allow_unused=True)
            norm = sum(float(g.abs().sum()) for g in grads if g is not None)
            if group in should:
                assert norm > 0, f"{name} does not reach {group}"
            else:
                assert norm == 0, f"{name} leaks into {group}"


def test_a_few_steps_reduce_the_loss_on_a_fixed_batch():
    model = tiny_model()
    _, batch, sizes, targets = scene()
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    totals = []
    for step in range(12):
        losses = model(batch, sizes, targets, iteration=2000, generator=torch.Generator().manual_seed(step))
        total = sum(losses.values())
        opt.zero_grad()
        total.backward()
        opt.step()
        totals.append(total.item())
    assert totals[-1] < 0.8 * totals[0], totals


def test_images_without_boxes_give_zero_mask_losses_that_touch_all_parameters():
    from seg2d.targets import ImageTargets

    model = tiny_model()
    _, batch, sizes, _ = scene()
    empty = [ImageTargets(torch.zeros(0, 4), torch.zeros(0, dtype=torch.long), torch.zeros(0, 100, 2),
                          torch.zeros(0, 100), torch.zeros(0, 200, 2), torch.zeros(0, 200, 3),
                          torch.zeros(0, 200, dtype=torch.bool)) for _ in range(2)]
    losses = model(batch, sizes, empty, iteration=2000)
    for k in ("loss_prj", "loss_pairwise", "loss_point", "loss_gcr", "loss_fcos_loc"):
        assert losses[k].item() == 0.0
    assert losses["loss_fcos_cls"].item() > 0
    sum(losses.values()).backward()
    assert all(p.grad is not None for p in model.parameters() if p.requires_grad)


def test_an_image_without_boxes_does_not_change_the_other_images_mask_losses():
    from seg2d.targets import ImageTargets

    model = tiny_model()
    _, batch, sizes, targets = scene()
    empty = ImageTargets(torch.zeros(0, 4), torch.zeros(0, dtype=torch.long), torch.zeros(0, 100, 2),
                         torch.zeros(0, 100), torch.zeros(0, 200, 2), torch.zeros(0, 200, 3),
                         torch.zeros(0, 200, dtype=torch.bool))
    mixed = model(batch, sizes, [empty, targets[1]], iteration=2000, generator=torch.Generator().manual_seed(0))
    alone = model(batch[1:], sizes[1:], [targets[1]], iteration=2000, generator=torch.Generator().manual_seed(0))
    for k in ("loss_prj", "loss_pairwise", "loss_point", "loss_gcr", "loss_fcos_loc", "loss_fcos_ctr"):
        assert mixed[k].item() == pytest.approx(alone[k].item(), rel=1e-5), k


def test_mask_proposals_are_capped_and_spread_over_the_boxes():
    from seg2d.fcos import FCOSOutputs
    from seg2d.fcos_targets import FCOSTargets
    from seg2d.mask_losses import select_proposals

    n = 400
    gt = torch.full((1, n), -1, dtype=torch.long)
    gt[0, :300] = torch.arange(300) % 3  # 100 positives for each of 3 boxes
    quality_logit = torch.linspace(-3, 3, n)
    out = FCOSOutputs(cls_logits=quality_logit[None, :, None].repeat(1, 1, 10), reg=torch.zeros(1, n, 4),
                      ctrness=torch.zeros(1, n), params=torch.zeros(1, n, 169), locations=torch.zeros(n, 2),
                      loc_levels=torch.zeros(n, dtype=torch.long), loc_strides=torch.full((n,), 8.0))
    targets = FCOSTargets(torch.zeros(1, n, dtype=torch.long), torch.zeros(1, n, 4), gt)
    im, loc = select_proposals(out, targets, 64)
    assert (im == 0).all() and len(loc) == 63  # 64 // 3 = 21 per box
    for g in range(3):
        mine = loc[gt[0, loc] == g]
        assert len(mine) == 21
        # the best 21 of that box's 100 locations (quality grows with the location index here)
        assert sorted(mine.tolist()) == sorted(torch.arange(g, 300, 3)[-21:].tolist())


def test_fp32_and_bf16_compute_give_close_losses_and_gradients():
    """compute.precision bf16 runs the network under autocast; the losses stay fp32 and near the fp32 ones."""
    _, batch, sizes, targets = scene()
    results = {}
    for precision in (torch.float32, torch.bfloat16):
        model = tiny_model("lwsis").set_compute(precision)
        losses = model(batch, sizes, targets, iteration=2000, generator=torch.Generator().manual_seed(0))
        assert all(v.dtype == torch.float32 and torch.isfinite(v) for v in losses.values())
        sum(losses.values()).backward()
        results[precision] = (losses, model.mask_branch.tower[-1].weight.grad.clone())
    (l32, g32), (l16, g16) = results[torch.float32], results[torch.bfloat16]
    for k in l32:
        assert l16[k].item() == pytest.approx(l32[k].item(), rel=0.05, abs=0.02), k
    assert F.cosine_similarity(g32.flatten(), g16.flatten(), dim=0) > 0.95


def test_auto_precision_falls_back_to_fp32_without_bf16_units(monkeypatch):
    from seg2d import precision as prec

    monkeypatch.setattr(prec, "cpu_has_bf16_units", lambda: False)
    assert prec.resolve_dtype("auto", "cpu") == torch.float32
    monkeypatch.setattr(prec, "cpu_has_bf16_units", lambda: True)
    assert prec.resolve_dtype("auto", "cpu") == torch.bfloat16
    assert prec.resolve_dtype("fp32", "cpu") == torch.float32  # the switch that forces fp32 anywhere


def test_stride4_mask_branch_on_the_pretrained_trunk_trains_and_predicts():
    model = tiny_model("lwsis", ("backbone.kind=efficientnet_lite0", "backbone.norm=frozen_bn",
                                 "backbone.freeze_blocks=3", "condinst.mask_branch_levels=[p2,p3]",
                                 "gcr.guide=imagenet"))
    assert model.mask_branch.stride == 4 and model.mask_head.feat_stride == 4 and model.guide_trunk is not None
    _, batch, sizes, targets = scene()
    losses = model(batch, sizes, targets, iteration=2000, generator=torch.Generator().manual_seed(0))
    assert all(torch.isfinite(v) for v in losses.values()) and losses["loss_gcr"].item() > 0
    sum(losses.values()).backward()
    assert model.fpn.output["c2"].weight.grad is not None and model.backbone._blocks[3]._project_conv.weight.grad is not None
    assert model.backbone._blocks[2]._project_conv.weight.grad is None  # frozen
    assert all(p.grad is None for p in model.guide_trunk.parameters())
    model.train()
    assert not model.guide_trunk.training  # its BN statistics never move
    raw = model.eval().predict(batch, sizes)
    assert raw[0].mask_stride == 4 and raw[0].mask_probs.shape[-2:] == (batch.shape[-2] // 4, batch.shape[-1] // 4)
