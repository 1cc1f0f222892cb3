"""Loaders for navcam's labelled data, as (mask path, class index) samples.

Two layouts are read:

* **Class folders** (`navcam sim dataset`, `navcam dataset export`, the thesis's own layout):
  `DIR/{Left,Straight,Right[,Blocked]}/` holding per sample `NNNN.floor.png` (the floor mask,
  255 floor / 0 other) beside `NNNN.left.png`, `NNNN.right.png`, `NNNN.disp.pfm`; or plain
  `*.png` / `*.jpg` images. When `DIR/train/` and `DIR/val/` hold class folders, they are taken
  as a ready-made split. When `DIR/labels.jsonl` (written by `navcam sim dataset`) names each
  sample's `world_seed`, the samples of one simulated world form one group, so that a split
  never puts views of the same room on both sides; otherwise every sample is its own group.
* **Sessions** (`session.toml` + `frames.jsonl`, images under `left/`): each line of
  `frames.jsonl` is a JSON object with an optional `label` and optional ground-truth file names;
  the floor mask is taken from the first of `floor`, `floor_mask`, `gt_floor`, `gt.floor`,
  `ground_truth.floor`, `truth.floor` that is present (relative to the session directory). A
  torn last line (a recording cut by a power loss) is skipped. Frames without a label (or with
  `Discard`) or without a mask are skipped and counted: a session from the cameras has no mask
  until a floor segmenter (issue 6) provides one.

Class indices follow `crate::nav::Label::ALL`: Left 0, Straight 1, Right 2, Blocked 3.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

LABELS = ("Left", "Straight", "Right", "Blocked")
MASK_KEYS = ("floor", "floor_mask", "gt_floor", "gt.floor", "ground_truth.floor", "truth.floor")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
# Names of a floor mask beside its sample's images (as `navcam eval` reads them).
MASK_SUFFIXES = (".floor.png", ".mask.png", "_mask.png", "-mask.png")
# File name endings of a sample's parts that are not plain images.
PART_SUFFIXES = (".left.png", ".right.png", ".disp.pfm", ".left.jpg", ".right.jpg") + MASK_SUFFIXES


@dataclass(frozen=True)
class Sample:
    """One labelled mask: `mask` is the image the classifier sees; `group` keeps near-duplicates
    (consecutive frames of a session) on the same side of a train/validation split."""

    mask: Path
    label: int
    group: str
    # Free distance per heading (metres, `crate::nav::HEADINGS_DEG` order, -30 first) where the
    # data has it (`navcam sim dataset`'s `labels.jsonl` field `f`), else None.
    free: tuple[float, ...] | None = None


@dataclass
class LoadReport:
    samples: list[Sample] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)

    def skip(self, why: str) -> None:
        self.skipped[why] = self.skipped.get(why, 0) + 1


def label_index(name: str) -> int:
    for i, l in enumerate(LABELS):
        if l.lower() == name.lower():
            return i
    raise ValueError(f"unknown label {name!r} (expected one of {LABELS})")


def class_folder(d: Path, label: str) -> Path | None:
    """`d`'s folder of `label`, named in any case (`Left`, `left`, `LEFT`), as `navcam eval`."""
    if (d / label).is_dir():
        return d / label
    if not d.is_dir():
        return None
    return next((p for p in sorted(d.iterdir()) if p.is_dir() and p.name.lower() == label.lower()), None)


def is_class_folders(d: Path) -> bool:
    return any(class_folder(d, l) is not None for l in LABELS)


def sim_records(d: Path) -> dict[str, tuple[int | None, tuple[float, ...] | None]]:
    """`navcam sim dataset`'s `labels.jsonl`: floor mask path (relative to `d`) -> (world seed,
    free distances), either None where the record lacks it. Empty without the file; a torn last
    line (a run still writing) is ignored."""
    path = d / "labels.jsonl"
    if not path.is_file():
        return {}
    out: dict[str, tuple[int | None, tuple[float, ...] | None]] = {}
    lines = path.read_text().splitlines()
    for k, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            if k == len(lines) - 1:
                continue
            raise ValueError(f"{path}: line {k + 1} is not JSON") from None
        if isinstance(rec.get("floor"), str):
            world = int(rec["world_seed"]) if "world_seed" in rec else None
            f = rec.get("f")
            free = tuple(float(v) for v in f) if isinstance(f, list) and len(f) == 7 else None
            if world is not None or free is not None:
                out[rec["floor"]] = (world, free)
    return out


def load_class_folders(d: Path, masks: str = "floor", report: LoadReport | None = None) -> LoadReport:
    """Samples of `d/{Left,Straight,Right,Blocked}/` (folder names in any case). `masks="floor"`
    takes `*.floor.png` (or `*.mask.png`, `*_mask.png`, `*-mask.png`); `masks="plain"` takes
    plain images (not `.left/.right` parts or masks of that name) as masks themselves.
    Samples of one simulated world share a group (see `sim_records`)."""
    report = report or LoadReport()
    if not is_class_folders(d):
        raise FileNotFoundError(f"{d}: no class folder ({', '.join(LABELS)}) found")
    records = sim_records(d)

    def group(p: Path) -> str:
        w = records.get(f"{p.parent.name}/{p.name}", (None, None))[0]
        return f"{d}:world {w}" if w is not None else f"{d}:{p.parent.name}/{p.name}"

    def free(p: Path) -> tuple[float, ...] | None:
        return records.get(f"{p.parent.name}/{p.name}", (None, None))[1]
    for i, name in enumerate(LABELS):
        folder = class_folder(d, name)
        if folder is None:
            continue
        for p in sorted(folder.iterdir()):
            n = p.name.lower()
            if masks == "floor":
                if n.endswith(MASK_SUFFIXES):
                    report.samples.append(Sample(p, i, group(p), free(p)))
                elif n.endswith(".left.png"):
                    stem = p.name[: -len(".left.png")]
                    names = [stem + s for s in MASK_SUFFIXES] + [stem + ".left.mask.png"]
                    if not any(p.with_name(m).exists() for m in names):
                        report.skip("class-folder sample without a .floor.png mask")
            elif masks == "plain":
                if n.endswith(IMAGE_SUFFIXES) and not n.endswith(PART_SUFFIXES):
                    report.samples.append(Sample(p, i, group(p)))
            else:
                raise ValueError(f"masks must be 'floor' or 'plain', not {masks!r}")
    return report


def _mask_field(frame: dict) -> str | None:
    for key in MASK_KEYS:
        node = frame
        for part in key.split("."):
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, str):
            return node
    return None


def load_session(d: Path, block: int = 50, report: LoadReport | None = None) -> LoadReport:
    """Labelled frames with a floor mask from the session at `d`. Frames are grouped in blocks
    of `block` consecutive sequence numbers, so that a split never separates near-duplicates."""
    report = report or LoadReport()
    if not (d / "session.toml").is_file():
        raise FileNotFoundError(f"{d}: not a session (no session.toml)")
    lines = (d / "frames.jsonl").read_text().splitlines()
    for k, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            frame = json.loads(line)
        except json.JSONDecodeError:
            if k == len(lines) - 1:
                report.skip("torn last line")
                continue
            raise ValueError(f"{d / 'frames.jsonl'}: line {k + 1} is not JSON") from None
        label = frame.get("label")
        if label is None or str(label).lower() == "discard":
            report.skip("frame without a label")
            continue
        mask = _mask_field(frame)
        if mask is None:
            report.skip("frame without a floor mask")
            continue
        seq = int(frame.get("seq", k))
        report.samples.append(Sample(d / mask, label_index(str(label)), f"{d}:{seq // block}"))
    return report


def load(d: Path, masks: str = "floor", report: LoadReport | None = None) -> LoadReport:
    """A class-folder tree or a session, whichever `d` is."""
    if (d / "session.toml").is_file():
        return load_session(d, report=report)
    return load_class_folders(d, masks=masks, report=report)
