"""The recipe: world -> seg2d variants -> painted splits -> det3d runs -> report, as resumable stages.

Every tool runs as its own process through its command-line script (the same commands a user would type,
recorded in each stage's ``log.txt``), so a stage can be rerun by hand and a killed recipe resumes
stage by stage, each tool from its own last checkpoint.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import yaml

from experiment.config import SEG_ROWS, ExperimentConfig, repo_path
from experiment.stages import Stage, run_command
from scenes.config import old_spelling, old_spelling_override
from scenes.fileio import atomic_write_json
from scenes.masks import masks_path
from seg2d.config import Seg2DConfig

SCRIPTS = repo_path("scripts")
PY = sys.executable


def _yaml(path: str) -> dict:
    """A config file's content: the stage key depends on what a config says, not on its file name."""
    return yaml.safe_load(repo_path(path).read_text()) or {}


def seg2d_key(config: dict, overrides: tuple[str, ...]) -> dict:
    """What a seg2d stage key records of its config and overrides. A key that moved (Seg2DConfig's
    RENAMED_KEYS: train.image_scale is now input.scale) is recorded under its old name, as every key written
    before the move has it: moving a field changes no result, so it must not rerun a finished stage."""
    return {"config": dict(old_spelling(Seg2DConfig, config)),
            "overrides": [old_spelling_override(Seg2DConfig, o) for o in overrides]}


@dataclass(frozen=True)
class Layout:
    """Where each stage writes, under the experiment's ``out`` folder."""

    out: Path

    def world(self) -> Path:
        return self.out / "world"

    def seg2d(self, variant: str, seed: int) -> Path:
        return self.out / "seg2d" / f"{variant}_s{seed}"

    def seg2d_checkpoint(self, variant: str, seed: int) -> Path:
        """The trained segmenter that evaluation and painting read."""
        return self.seg2d(variant, seed) / "train" / "model_final.pt"

    def painted(self, source: str) -> Path:
        return self.out / "painted" / source

    def det3d(self, row: str, seed: int) -> Path:
        return self.out / "det3d" / f"{row}_s{seed}"

    def gt_database(self, source: str) -> Path:
        """The GT-sampling database of one input (``raw``, ``oracle`` or a painted store's source)."""
        return self.out / "det3d" / "gt_database" / source


def det3d_launcher(processes: int) -> list:
    """The interpreter, or torchrun on this machine alone when a detector run is split over processes."""
    if processes == 1:
        return [PY]
    return [PY, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", str(processes)]


def paint_source(row: str, seed: int) -> str:
    """The painted store a row reads: the oracle's is shared by all seeds, a segmenter's is per seed."""
    return "oracle" if row == "oracle" else f"{row}_s{seed}"


class Recipe:
    """Builds the stages of one experiment; ``stages()`` lists them in dependency order."""

    def __init__(self, cfg: ExperimentConfig, out: Path):
        self.cfg = cfg
        self.layout = Layout(Path(out))
        d = cfg.data
        self.dataroot = str(self.layout.world() if d.world else Path(d.dataroot).expanduser().resolve())
        self.data_key = ({"world": _yaml(d.world), "seed": d.world_seed} if d.world else
                         {"dataroot": self.dataroot, "version": d.version})
        self._keys: dict[str, object] = {}

    # ---------------------------------------------------------------------------------- stages
    def stages(self) -> list[Stage]:
        cfg = self.cfg
        out = [self.data_stage()]
        for seed in cfg.seeds:
            out += [self.seg2d_stage(v, seed) for v in cfg.seg2d.variants]
        # Mask AP is read by the report alone, so the evaluations come last: the scheduler starts stages in
        # this order, and they then fill cores the painting and the detectors leave free.
        evals = [self.seg2d_eval_stage(v, seed) for seed in cfg.seeds for v in cfg.seg2d.variants]
        sources = []
        for seed in cfg.seeds:
            for row in cfg.painted_rows:
                s = paint_source(row, seed)
                if s not in sources:
                    sources.append(s)
                    out.append(self.paint_stage(row, seed))
        for seed in cfg.seeds:
            out += [self.det3d_stage(row, seed) for row in cfg.rows]
        return out + evals

    def _data_args(self) -> list[str]:
        return ["--data", self.dataroot, "--version", self.cfg.data.version]

    @property
    def side_by_side(self) -> bool:
        """Stages may run beside each other (``jobs`` > 1, experiment.schedule)."""
        return self.cfg.jobs > 1

    def _run(self, cmd: list, log_path: Path, stage: str, threads: int = 1) -> None:
        """One command of a stage. Beside other stages each process gets ``threads`` OpenMP threads (an
        intra-op thread that shares its core stalls its whole team) and its output goes to the log only."""
        env = {"OMP_NUM_THREADS": str(threads)} if self.side_by_side else None
        run_command(cmd, log_path, stage, env=env, echo=not self.side_by_side)

    def data_stage(self) -> Stage:
        d = self.cfg.data
        folder = self.layout.out / "stages" / "data"

        def run(f: Path, resume: bool) -> None:
            if d.world:
                self._run([PY, SCRIPTS / "make_synthetic.py", "--config", repo_path(d.world), "--seed", str(d.world_seed),
                           "--out", self.dataroot, "--workers", str(d.world_workers)], f / "log.txt", "data")
            need_masks = ["--need-masks"] if "oracle" in self.cfg.rows else []
            self._run([PY, "-m", "experiment.check_data", *self._data_args(), "--splits", d.train_split, d.val_split,
                       "--out", f / "data.json", *need_masks], f / "log.txt", "data")
        key = {"data": self.data_key, "splits": [d.train_split, d.val_split]}
        self._keys["data"] = key
        return Stage("data", folder, key, run, {"summary": str(folder / "data.json")},
                     cores=d.world_workers if d.world else 1)

    def seg2d_stage(self, variant: str, seed: int) -> Stage:
        """Training only: painting waits on the checkpoint, not on the evaluation (seg2d_eval_stage)."""
        s, d = self.cfg.seg2d, self.cfg.data
        folder = self.layout.seg2d(variant, seed)
        config = repo_path(f"{s.config_dir}/{variant}.yaml")
        sets = [a for o in s.overrides for a in ("--set", o)]
        threads = ["--threads", str(s.threads)] if s.threads else []
        cores = s.threads or 1

        def run(f: Path, resume: bool) -> None:
            train = f / "train"
            again = ["--resume"] if (train / "checkpoint_last.pt").is_file() else []
            self._run([PY, SCRIPTS / "train_seg2d.py", "--config", config, *self._data_args(), "--split", d.train_split,
                       "--out", train, "--seed", str(seed), "--device", self.cfg.device, *threads, *sets, *again],
                      f / "log.txt", f"seg2d {variant} seed {seed}", cores)
        key = {"data": self._keys["data"], "variant": variant, **seg2d_key(_yaml(str(config)), s.overrides),
               "seed": seed, "train_split": d.train_split}
        self._keys[f"seg2d/{variant}/{seed}"] = key
        return Stage(f"seg2d {variant} seed {seed}", folder, key, run,
                     {"checkpoint": str(self.layout.seg2d_checkpoint(variant, seed))}, needs=("data",), cores=cores)

    def seg2d_eval_stage(self, variant: str, seed: int) -> Stage:
        """COCO mask AP of a trained segmenter on the validation masks, in ``seg2d/<variant>_s<seed>/eval``.
        Beside other stages it takes one core (one thread); alone, the segmenter's ``threads``."""
        s, d = self.cfg.seg2d, self.cfg.data
        folder = self.layout.seg2d(variant, seed) / "eval"
        threads = 1 if self.side_by_side else s.threads

        def run(f: Path, resume: bool) -> None:
            if not masks_path(self.dataroot, d.version).is_file():
                # Real nuScenes ships no 2D masks: mask AP cannot be measured, and the report says so.
                atomic_write_json(f / "skipped.json", {"reason": f"no {masks_path(self.dataroot, d.version)}"})
                return
            self._run([PY, SCRIPTS / "eval_seg2d.py", "--ckpt", self.layout.seg2d_checkpoint(variant, seed), *self._data_args(), "--split", d.val_split,
                       "--out", f, "--every", str(s.eval_every), "--device", self.cfg.device,
                       *(["--threads", str(threads)] if threads else [])],
                      f / "log.txt", f"seg2d eval {variant} seed {seed}", threads or 1)
        key = {"seg2d": self._keys[f"seg2d/{variant}/{seed}"], "split": d.val_split, "every": s.eval_every}
        return Stage(f"seg2d eval {variant} seed {seed}", folder, key, run, {"metrics": str(folder / "metrics.json")},
                     needs=(f"seg2d {variant} seed {seed}",), cores=threads or 1)

    def paint_stage(self, row: str, seed: int) -> Stage:
        p, d = self.cfg.paint, self.cfg.data
        source = paint_source(row, seed)
        folder = self.layout.painted(source)
        seg = SEG_ROWS.get(row)
        if seg is None:
            src_args, src_key = ["--oracle", "--oracle-stride", str(p.oracle_stride)], {"oracle": p.oracle_stride}
        else:
            ckpt = self.layout.seg2d_checkpoint(seg, seed)
            src_args = ["--seg", str(ckpt)]
            if p.seg_input_scale is not None:
                src_args += ["--seg-input-scale", str(p.seg_input_scale)]
            src_args += ["--seg-map-size", p.seg_map_size]
            src_key = {"seg2d": self._keys[f"seg2d/{seg}/{seed}"], "input_scale": p.seg_input_scale,
                       "map_size": p.seg_map_size}
            if p.seg_min_score > 0:  # only then in the key, so stores painted before the option stay valid
                src_args += ["--seg-min-score", str(p.seg_min_score)]
                src_key["min_score"] = p.seg_min_score
            if p.seg_cross_class_iou < 1:  # likewise
                src_args += ["--seg-cross-class-iou", str(p.seg_cross_class_iou)]
                src_key["cross_class_iou"] = p.seg_cross_class_iou
            if p.seg_depth_gate is not None:  # likewise
                src_args += ["--seg-depth-gate", str(p.seg_depth_gate)]
                src_key["depth_gate_margin"] = p.seg_depth_gate
                if p.seg_depth_gate_quantile != 0.5:  # likewise
                    src_args += ["--seg-depth-gate-quantile", str(p.seg_depth_gate_quantile)]
                    src_key["depth_gate_quantile"] = p.seg_depth_gate_quantile
            if p.seg_ground_height is not None:  # likewise
                src_args += ["--seg-ground-height", str(p.seg_ground_height)]
                src_key["ground_height"] = p.seg_ground_height
            if p.seg_precision is not None:  # likewise; "auto" keys as "auto": the store records what it ran
                src_args += ["--seg-precision", p.seg_precision]
                src_key["precision"] = p.seg_precision
        sets = list(p.overrides) + (["occlusion.enabled=true"] if row == "lwsis_occlusion" else [])

        def run(f: Path, resume: bool) -> None:
            for split in (d.train_split, d.val_split):
                self._run([PY, SCRIPTS / "paint_dataset.py", *self._data_args(), "--split", split, *src_args,
                           "--out", f / split, "--nsweeps", str(p.nsweeps), "--workers", str(p.workers),
                           "--config", repo_path(p.config), *[a for o in sets for a in ("--set", o)],
                           "--device", self.cfg.device], f / "log.txt", f"paint {source} {split}")
        key = {"data": self._keys["data"], "source": src_key, "config": _yaml(p.config), "overrides": sets,
               "nsweeps": p.nsweeps}
        self._keys[f"paint/{source}"] = key
        needs = ("data",) if seg is None else ("data", f"seg2d {seg} seed {seed}")
        return Stage(f"paint {source}", folder, key, run, {"store": str(folder)}, needs=needs, cores=max(1, p.workers))

    def det3d_stage(self, row: str, seed: int) -> Stage:
        c, d = self.cfg.det3d, self.cfg.data
        folder = self.layout.det3d(row, seed)
        config = c.painted if row != "raw" and c.painted else c.raw    # the row is recorded in the stage key
        painted = [] if row == "raw" else ["--painted", str(self.layout.painted(paint_source(row, seed)))]
        source = "raw" if row == "raw" else paint_source(row, seed)
        gt_db = self.layout.gt_database(source)  # shared by the seeds of a row
        sets = [a for o in (*c.overrides, f"train.seed={seed}") for a in ("--set", o)]
        # beside other stages a process takes one thread unless told otherwise (train_det3d.py would count
        # the machine's cores as its own)
        per_process = c.threads or 1
        threads = ["--threads", str(per_process)] if c.threads or self.side_by_side else []
        also = ["--eval-also", d.train_split] if c.eval_train else []

        def run(f: Path, resume: bool) -> None:
            again = ["--resume"] if (f / "checkpoint.pt").is_file() else []
            self._run([*det3d_launcher(c.processes), SCRIPTS / "train_det3d.py", "--config", repo_path(config),
                       *self._data_args(),
                       "--train-split", d.train_split, "--val-split", d.val_split, *painted, "--out", f,
                       "--gt-db", gt_db, "--device", self.cfg.device, *threads, *also, *sets, *again],
                      f / "log.txt", f"det3d {row} seed {seed}", per_process)
        key = {"data": self._keys["data"], "row": row, "config": _yaml(config), "overrides": list(c.overrides),
               "seed": seed, "painted": self._keys.get(f"paint/{source}"),
               **({"processes": c.processes} if c.processes > 1 else {}),   # 1: the keys of earlier runs
               **({"eval_train": True} if c.eval_train else {})}
        needs = ("data",) if row == "raw" else ("data", f"paint {source}")
        if source in ("raw", "oracle") and seed != self.cfg.seeds[0]:
            needs += (f"det3d {row} seed {self.cfg.seeds[0]}",)     # the seeds share its GT database: built once
        return Stage(f"det3d {row} seed {seed}", folder, key, run,
                     {"metrics": str(folder / f"metrics_{d.val_split}.json"),
                      "results": str(folder / f"results_{d.val_split}.json")},
                     needs=needs, cores=c.processes * per_process)
