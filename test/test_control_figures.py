"""`nao-walk figures` writes every PNG and the key numbers of figures.json."""

from __future__ import annotations

import json
from pathlib import Path

from walk_control.cli import main


def test_figures_command(tmp_path: Path) -> None:
    """All six PNGs are written (non-trivial size) and figures.json holds the Fig. 4.6 numbers."""
    assert main(["figures", "--out", str(tmp_path)]) == 0
    names = ["fig2_4", "fig3_2", "fig4_3", "fig4_4", "fig4_5", "fig4_6"]
    sizes = {n: (tmp_path / f"{n}.png").stat().st_size for n in names}
    print("PNG sizes [bytes]:", sizes)
    assert all(s > 20_000 for s in sizes.values())
    numbers = json.loads((tmp_path / "figures.json").read_text())
    print("figures.json fig4_6:", numbers["fig4_6"])
    assert abs(numbers["fig4_6"]["zmp_diff_T+2_m"]) < 1e-9
    assert numbers["fig2_4"]["com_before_step_without_preview_m"] == 0.0
    rms = numbers["fig3_2_rms_zmp_error_m"]
    assert rms["100"] < rms["60"] < rms["40"] < rms["20"]
