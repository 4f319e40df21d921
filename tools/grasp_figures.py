"""The grasp figures of finished MuJoCo runs (docs/physics.md §6): one markdown row per run
folder, from its metrics.json (the plant's grasp metrics) and log.csv (the model-side error
the controller saw).

    PYTHONPATH=src python tools/grasp_figures.py results/RUN [results/RUN2 ...]

Columns: held / lost at; the true error of the object task on the real ball (max and RMS
after its settle, ``grasp.truth``; max after 10 s, ``tracking_error_max_after_10s_mm``); the
model-side error after settle; drift in the grasp frame; pad normal forces min/mean/max per
finger; the friction used (tangential |f_t|/f_n, and the elliptic cone's usage with the
torsional term) and the cone margin; how long some contact was on its cone, and when last.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def _f(v, fmt: str = ".3g") -> str:
    return "—" if v is None else format(v, fmt)


def row(folder: Path) -> str:
    """One markdown table row of the run in ``folder``."""
    met = json.loads((folder / "metrics.json").read_text())
    g = met.get("grasp") or {}
    held = "yes" if g.get("held") else f"**lost at {_f(g.get('lost_at'))} s**"
    truth = next(iter((g.get("truth") or {}).values()), {})
    mm = (lambda v: None if v is None else 1e3 * v)
    model = met.get("tasks", {}).get("object", {}).get("max_err_after_settle")
    forces = " / ".join(
        f"{_f(v['min'], '.2f')}–{_f(v['mean'], '.2f')}–{_f(v['max'], '.2f')}"
        for v in (g.get("normal_force") or {}).values())
    cells = [folder.name, held,
             f"{_f(mm(truth.get('max_err_after_settle')))} / {_f(mm(truth.get('rms_err_after_settle')))}",
             _f(g.get("tracking_error_max_after_10s_mm")), _f(mm(model)),
             _f(g.get("drift_max_mm")), forces,
             f"{_f(g.get('friction_ratio_max'), '.2f')} / {_f(g.get('friction_cone_usage_max'), '.2f')}",
             _f(g.get("friction_cone_margin"), ".2f"),
             f"{_f(g.get('friction_cone_on_time_s'))} s ({_f(g.get('friction_cone_on_fraction'), '.0%')}), "
             f"last at {_f(g.get('friction_cone_last_on_s'))} s"]
    return "| " + " | ".join(cells) + " |"


HEADER = ("| run | held | true error after settle, max / RMS (mm) | true max after 10 s (mm) "
          "| model-side max after settle (mm) | drift max (mm) | f_n min–mean–max per finger (N) "
          "| friction used: \\|f_t\\|/f_n / cone | cone margin | on the cone: time (share), last at |\n"
          "|---|---|---|---|---|---|---|---|---|---|")


def main(argv: list[str] | None = None) -> int:
    """Print the table of the run folders given."""
    folders = [Path(a) for a in (sys.argv[1:] if argv is None else argv)]
    if not folders:
        print(__doc__)
        return 2
    print(HEADER)
    for f in folders:
        print(row(f))
    return 0


if __name__ == "__main__":
    sys.exit(main())
