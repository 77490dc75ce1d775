"""Window-wise binary masks equal the thresholded dense masks exactly; the single interpolation is registered."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st

from seg2d.fcos_postprocess import Detections
from seg2d.inference import _to_image_frame, binary_masks
from seg2d.layers import upsample_cells
from seg2d.model import RawPrediction


def _raw(probs: torch.Tensor, model_hw) -> RawPrediction:
    n = probs.shape[0]
    det = Detections(torch.zeros(n, 4), torch.ones(n), torch.zeros(n, dtype=torch.long), torch.zeros(n, 2),
                     torch.zeros(n, dtype=torch.long), torch.zeros(n, 1))
    return RawPrediction(det, probs, model_hw, 4)


@settings(max_examples=40)
@given(seed=st.integers(0, 10_000), cells=st.tuples(st.integers(1, 12), st.integers(1, 16)),
       scale=st.sampled_from([0.4, 0.5, 1.0, 2.0]), blobs=st.integers(0, 4))
def test_window_binary_masks_equal_thresholded_dense_masks(seed, cells, scale, blobs):
    g = torch.Generator().manual_seed(seed)
    h, w = cells
    probs = torch.rand((blobs + 1, h, w), generator=g) * 0.5  # every cell <= 0.5: no mask ...
    for k in range(1, blobs + 1):  # ... except for instances with a hot blob, anywhere (borders included)
        r, c = int(torch.randint(0, h, (1,), generator=g)), int(torch.randint(0, w, (1,), generator=g))
        probs[k, r : r + 2, c : c + 3] = 0.5 + 0.5 * torch.rand((min(2, h - r), min(3, w - c)), generator=g)
    model_hw = (4 * h - int(torch.randint(0, 4, (1,), generator=g)), 4 * w)  # the unpadded model input
    out_hw = (max(1, round(model_hw[0] / scale)), max(1, round(model_hw[1] / scale)))
    dense = (_to_image_frame(probs, 4, model_hw, out_hw) > 0.5).numpy()
    fast = binary_masks(_raw(probs, model_hw), out_hw, 0.5)
    assert fast.shape == (*out_hw, blobs + 1) and fast.flags.f_contiguous
    np.testing.assert_array_equal(np.moveaxis(fast, -1, 0), dense)
    assert not fast[..., 0].any()


def test_at_the_model_resolution_the_interpolation_is_upsample_cells_to_pixels():
    x = torch.rand(3, 5, 7, generator=torch.Generator().manual_seed(0))
    up = upsample_cells(x[None], 4, 1)[0]  # [3, 20, 28]
    torch.testing.assert_close(_to_image_frame(x, 4, (20, 28), (20, 28)), up, rtol=0, atol=1e-5)
    # At half the resolution (input_scale 0.5 -> output twice the model size) cell k still lands on
    # output pixel 2 (4k + 2) + 0.5: a single hot cell's mask is centred there.
    one = torch.zeros(1, 5, 7)
    one[0, 2, 3] = 1.0
    big = _to_image_frame(one, 4, (20, 28), (40, 56))[0]
    ys, xs = np.nonzero(big.numpy() > 0.5)
    assert ys.mean() == pytest.approx(2 * (4 * 2 + 2) + 0.5) and xs.mean() == pytest.approx(2 * (4 * 3 + 2) + 0.5)
