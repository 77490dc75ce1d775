"""Which losses train the segmenter: three explicit switches, with the variant names as presets.

``losses.mask`` is what supervises the masks ("box": BoxInst projection + pairwise; "projection": BoxInst's
projection term alone, the shared box stage's; "mask": CondInst dice against the GT mask; "points": PointSup
BCE at GT-labelled points), ``losses.pla`` turns the LiDAR point
loss on, and ``losses.gcr`` picks the GCR cues ("off", "img", "geo", "img+geo"). The training code reads
only these; the variant is the label that tables and run folders show.

A switch left out (None) takes the variant's preset, so every variant YAML and every checkpoint written
before the switches existed loads as it trained (``scenes.config.config_diff`` sees no difference). An
explicit switch must agree with a preset variant, so that a table row never names losses it did not train;
another combination takes a label of its own and then states all three switches.
"""
from __future__ import annotations

from dataclasses import dataclass

from scenes.config import ConfigError, require

__all__ = ["ALL_VARIANTS", "GCR_CUES", "GT_MASK_SUPERVISIONS", "MASK_SUPERVISIONS", "PRESETS", "REFERENCE_VARIANTS",
           "STAGE_VARIANTS", "VARIANTS", "LossConfig"]

MASK_SUPERVISIONS = ("box", "projection", "mask", "points")
GT_MASK_SUPERVISIONS = ("mask", "points")  # the two that read ground-truth masks (seg2d.supervision)
GCR_CUES = ("off", "img", "geo", "img+geo")
SWITCHES = ("mask", "pla", "gcr")


@dataclass(frozen=True)
class LossConfig:
    mask: str | None = None
    pla: bool | None = None
    gcr: str | None = None

    def __post_init__(self) -> None:
        require(self.mask is None or self.mask in MASK_SUPERVISIONS, "mask",
                f"must be one of {', '.join(MASK_SUPERVISIONS)}, got {self.mask!r}")
        require(self.gcr is None or self.gcr in GCR_CUES, "gcr",
                f"must be one of {', '.join(GCR_CUES)}, got {self.gcr!r}")

    def resolved(self, variant: str) -> "LossConfig":
        """The switches with the variant's preset filled in where left out (ConfigError keys: losses.*)."""
        preset = PRESETS.get(variant)
        if preset is None:
            missing = [f"losses.{k}" for k in SWITCHES if getattr(self, k) is None]
            require(not missing, "variant", f"{variant!r} is not a preset ({', '.join(PRESETS)}); a run with "
                                            f"its own label states every loss switch, missing {', '.join(missing)}")
            return self
        for k in SWITCHES:
            own, preset_value = getattr(self, k), getattr(preset, k)
            if own is not None and own != preset_value:
                raise ConfigError(f"losses.{k}", f"variant {variant} trains with {k} {preset_value!r}, got {own!r}; "
                                                 "another combination needs a variant label of its own")
        return preset

    @property
    def use_gcr(self) -> bool:
        return self.gcr not in (None, "off")

    @property
    def gcr_use_img(self) -> bool:
        return self.gcr in ("img", "img+geo")

    @property
    def gcr_use_geo(self) -> bool:
        return self.gcr in ("geo", "img+geo")


# The ablation of LWSIS Table 4, in its order.
_TABLE4 = {
    "boxinst": LossConfig("box", False, "off"),
    "boxinst_pla": LossConfig("box", True, "off"),
    "boxinst_gcr_img": LossConfig("box", False, "img"),
    "boxinst_gcr_geo": LossConfig("box", False, "geo"),
    "boxinst_pla_gcr_img": LossConfig("box", True, "img"),
    "lwsis": LossConfig("box", True, "img+geo"),
}
# The labelled reference rows of LWSIS Table 1. They read GROUND-TRUTH MASKS (only through
# seg2d.supervision), so they are ceilings / other annotation budgets, not weak results:
# condinst_full: CondInst's dice loss against each box's GT mask (full mask supervision);
# pointsup: PointSup, 10 GT-labelled points per box (point annotations);
# lwsis_pointsup: PointSup + PLA + GCR (image and geometry), LWSIS's LiDAR losses on top.
_TABLE1 = {
    "condinst_full": LossConfig("mask", False, "off"),
    "pointsup": LossConfig("points", False, "off"),
    "lwsis_pointsup": LossConfig("points", True, "img+geo"),
}
# Training stages that are no table row. box_stage: the shared box-only detector stage that every variant
# can fine-tune from (train.init_from; scripts/run_seg2d_ablation.py --shared-box-stage). FCOS on the weak
# boxes + BoxInst's projection term, which needs nothing but those boxes and is the one mask term that
# every box-supervised row trains (all of Table 4, PointSup). Left to the fine-tunes: the colour pairwise
# term (an image prior of BoxInst's, absent from the reference rows), PLA and GCR (LiDAR), GT masks / points.
_STAGES = {
    "box_stage": LossConfig("projection", False, "off"),
}
PRESETS: dict[str, LossConfig] = {**_TABLE4, **_TABLE1, **_STAGES}
VARIANTS = tuple(_TABLE4)
REFERENCE_VARIANTS = tuple(_TABLE1)
STAGE_VARIANTS = tuple(_STAGES)
ALL_VARIANTS = VARIANTS + REFERENCE_VARIANTS  # the table rows (a stage is none)
