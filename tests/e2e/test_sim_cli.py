"""``insitu sim assemble``: the JSON it prints, and bad input as exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.cli import main

DESIGN = Path(__file__).parents[2] / "examples" / "curved-wall.json"


def test_bad_design_is_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"name": "no surface"}))
    assert main(["sim", "assemble", "--design", str(bad), "--json"]) == 2
    assert "Invalid wall design" in capsys.readouterr().err
    bad.write_text("{not json")
    assert main(["sim", "assemble", "--design", str(bad), "--json"]) == 2
    assert main(["sim", "assemble", "--design", str(DESIGN), "--time-scale", "0", "--json"]) == 2
    assert main(["sim", "assemble", "--design", str(DESIGN), "--blocks", "0", "--json"]) == 2
    assert main(["sim", "assemble", "--design", str(DESIGN), "--stream-to", "http://127.0.0.1:1", "--json"]) == 2


@pytest.mark.slow
def test_one_block_prints_the_result_fields(capsys):
    assert main(["sim", "assemble", "--design", str(DESIGN), "--blocks", "1", "--seed", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in (
        "blocks_planned",
        "blocks_placed",
        "mean_position_error_mm",
        "max_position_error_mm",
        "max_yaw_error_deg",
        "wall_clock_s",
    ):
        assert key in out
    assert out["blocks_planned"] == out["blocks_placed"] == 1
    assert out["max_position_error_mm"] <= 3.0 and out["max_yaw_error_deg"] <= 1.0
