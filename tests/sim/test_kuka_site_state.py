"""``insitu sim kuka --design --state FILE``: the simulated site keeps itself in its state file and a site
started again with that file is the same site (``sim.kuka_site.KukaSite``; the whole restart through the
gateway, the API and the achiever is ``tests/distributed/test_achiever_distributed.py``'s)."""

from __future__ import annotations

import json

import pytest

from sim.base_camera import StreamTarget
from sim.kuka import ControllerConfig
from sim.kuka_site import KukaSite
from tests.assembly.test_sim_world_resume import BLOCK, DESIGN, assert_same_mid_run_site, put_mid_run

TARGET = StreamTarget("http://127.0.0.1:9", 1, "token")  # never reached: the sites here do not start


def kuka_site(state) -> KukaSite:
    return KukaSite(DESIGN, ("127.0.0.1", 9), TARGET, ControllerConfig(), state=state)


def test_a_site_started_with_its_state_file_is_the_site_that_kept_it(tmp_path):
    state = tmp_path / "site-state.json"
    first = kuka_site(state)
    try:
        assert not first.resumed
        T_wall = put_mid_run(first)
    finally:
        first.close()  # keeps the state as the site stands
    again = kuka_site(state)
    try:
        assert again.resumed
        assert_same_mid_run_site(first, again, T_wall)
    finally:
        again.close()


def test_a_state_file_of_another_site_is_refused(tmp_path):
    state = tmp_path / "site-state.json"
    first = kuka_site(state)
    first.close()
    kept = json.loads(state.read_text())
    kept["world"]["blocks"].pop(BLOCK)
    state.write_text(json.dumps(kept))
    with pytest.raises(ValueError, match="other blocks"):
        kuka_site(state)
    assert json.loads(state.read_text()) == kept  # left as it was
