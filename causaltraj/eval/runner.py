"""``causaltraj eval SUBCOMMAND ...``: the paper's evaluation protocols, one command each.

Sub-commands (each writes a markdown table and a CSV, atomically, under ``--out``):

* ``robustness``: test-time perturbations (curvature-scaled noise α = 8, 16; 20 % / 40 % dropped
  frames) per model — paper Table 5 (:mod:`causaltraj.eval.robustness`);
* ``generalisation``: train on each domain, test on every other, matrix + heatmap PNG + KS statistics
  of the domains — paper Figure 4 (:mod:`causaltraj.eval.generalisation`);
* ``ablation``: variants A–E of the native model — paper Tables 7–8 (:mod:`causaltraj.eval.ablation`);
* ``efficiency``: the ``causaltraj bench`` figures of several configs in one process — paper Table 6
  (:mod:`causaltraj.eval.efficiency`);
* ``sensitivity``: how far each model's predictions move when one input group (history, neighbours
  by type, map and its attributes, BEV) is removed (:mod:`causaltraj.eval.sensitivity`);
* ``modes``: whether a multimodal model ranks its right mode first — minADE_1 against minADE_K, the
  top mode's rank, the probability of the best mode, entropy and spread of the modes
  (:mod:`causaltraj.eval.mode_diagnostics`);
* ``gradients``: which part of the loss reaches which module group of a trained model, and whether
  the regression and the mode score pull shared parameters apart (:mod:`causaltraj.eval.gradient_flow`).

``causaltraj eval SUBCOMMAND --help`` lists each one's options.
"""

from __future__ import annotations

import importlib

#: sub-command → module whose ``main(argv) -> int`` runs it
SUBCOMMANDS: dict[str, str] = {
    "robustness": "causaltraj.eval.robustness",
    "generalisation": "causaltraj.eval.generalisation",
    "generalization": "causaltraj.eval.generalisation",
    "ablation": "causaltraj.eval.ablation",
    "efficiency": "causaltraj.eval.efficiency",
    "sensitivity": "causaltraj.eval.sensitivity",
    "modes": "causaltraj.eval.mode_diagnostics",
    "gradients": "causaltraj.eval.gradient_flow",
}


def main(argv: list[str] | None = None) -> int:
    args = list(argv or [])
    if not args or args[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if args else 2
    name, rest = args[0], args[1:]
    if name not in SUBCOMMANDS:
        print(
            f"causaltraj eval: unknown sub-command {name!r}; expected one of "
            f"{', '.join(sorted(set(SUBCOMMANDS) - {'generalization'}))}"
        )
        return 2
    return int(importlib.import_module(SUBCOMMANDS[name]).main(rest) or 0)
