"""ApolloScape challenge submission writer (a Lightning ``BasePredictionWriter``).

Configured in YAML under ``trainer.callbacks``; active only in ``causaltraj predict``. For every
predicted object it writes one line per future frame, ``frame_id object_id object_type x y``
(world frame, metres), the frames being the last observed frame + 1 … + T_f, the most probable mode,
lines sorted by frame then object — the layout ``evaluation.py`` of the challenge reads (it walks the
result frames in file order, six per sequence). The file is written to a temporary name in the same
folder, fsynced and renamed when prediction ends (:class:`causaltraj.eval.submission_writer.SubmissionWriter`),
so it is never half-written.
"""

from __future__ import annotations

import torch

from causaltraj.data.apolloscape import parse_sample_id
from causaltraj.eval.submission_writer import SubmissionWriter
from causaltraj.io_files import atomic_write_bytes


class ApolloScapeSubmissionWriter(SubmissionWriter):
    """Args:
    output_path: the submission text file to write; a relative path is taken inside the run
        folder (``trainer.default_root_dir``, which the CLI points at the run's own folder).
    decimals: digits after the decimal point of x and y.
    """

    def __init__(self, output_path: str = "submission.txt", decimals: int = 3) -> None:
        super().__init__(output_path)
        self.decimals = decimals

    def write_file(self, sample_ids: list[str], trajectories_global: torch.Tensor, probs: torch.Tensor) -> str:
        best = probs.argmax(-1)
        xy = trajectories_global[torch.arange(len(sample_ids)), best]  # B × T × 2, the most probable mode
        rows: list[tuple[int, int, int, float, float]] = []
        for sid, path in zip(sample_ids, xy.tolist()):
            meta = parse_sample_id(sid)
            for step, (x, y) in enumerate(path, 1):
                rows.append((meta["frame"] + step, meta["object"], meta["type"], x, y))
        rows.sort(key=lambda r: (r[0], r[1]))
        d = self.decimals
        text = "".join(f"{f} {o} {t} {x:.{d}f} {y:.{d}f}\n" for f, o, t, x, y in rows)
        atomic_write_bytes(self.output_path, text.encode())
        # one sample = one object in one 6-frame window
        return (
            f"ApolloScape submission: {len(rows)} lines for {len(sample_ids)} object-windows "
            f"({len({r[1] for r in rows})} distinct object ids) written to {self.output_path}"
        )
