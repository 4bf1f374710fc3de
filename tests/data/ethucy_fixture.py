"""Small ETH/UCY files in the standard ``frame<TAB>ped_id<TAB>x<TAB>y`` format, generated (never copied).

:func:`write_scene` writes 21 frames (ids 780, 790, …, 980) so that exactly two 8 + 12 windows exist:

* ped 1: x = 0.5·i for steps i ≤ 7, then x = 3.5 + (i − 7): constant velocity errs by 0.5·k at future
  step k in window 0 (ADE 3.25, FDE 6) and is exact in window 1 (the speed-up is observed);
* ped 2: steps 0..18 only → never in all 20 frames of a window → a neighbour, never a target;
* ped 3: static at (5, 5) → error 0.
"""

from __future__ import annotations

from pathlib import Path

EXPECTED = {"samples": 4, "minADE_1": (3.25 + 0 + 0 + 0) / 4, "minFDE_1": 6.0 / 4}


def scene_rows(frame0: int = 780, ped_offset: int = 0) -> list[str]:
    rows = []
    for i in range(21):
        f = frame0 + 10 * i
        rows.append(f"{f}\t{ped_offset + 1}.0\t{0.5 * i if i <= 7 else 3.5 + (i - 7):.2f}\t0.00")
        if i <= 18:
            rows.append(f"{f}\t{ped_offset + 2}.0\t{10 - 0.4 * i:.2f}\t1.00")
        rows.append(f"{f}\t{ped_offset + 3}.0\t5.00\t5.00")
    return rows


def write_scene(path: Path, frame0: int = 780, ped_offset: int = 0) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(scene_rows(frame0, ped_offset)) + "\n")
    return path


def write_layout(root: Path, scene: str = "eth") -> Path:
    """``root/<scene>/{train,val,test}/`` with one fixture file each (different ped ids)."""
    for k, split in enumerate(("train", "val", "test")):
        write_scene(root / scene / split / f"fixture_{split}.txt", ped_offset=100 * k)
    return root
