"""The state of a simulated assembly site that outlives its process: the blocks as they lie (and the one in
the gripper), the arm's axes and the gripper, as JSON.

The embedded achiever stores it with the run at each completed step (``assembly_runs.sim_world``) and a
restarted process restores it before the site starts, so the run resumes on the same site, the blocks it
placed where they were, not on a fresh one. The distributed mode's simulated site (``insitu sim kuka
--design --state FILE``, :class:`sim.kuka_site.KukaSite`) keeps the same JSON in its own file, as a real
site keeps its blocks where they lie while its controller restarts.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from sim.kuka import SimulatedKukaController
from sim.scene import AssemblySite


class SimulatedSite(Protocol):
    """What a simulated site's state is: its world (:class:`sim.scene.AssemblySite`) and its arm's controller
    (``sim.assembly.AssemblySimulation``, ``sim.kuka_site.KukaSite``)."""

    site: AssemblySite
    controller: SimulatedKukaController


def site_snapshot(simulation: SimulatedSite) -> dict[str, Any]:
    """The site as it stands: ``{"world": AssemblyWorld.snapshot(), "q_rad": [6 axes], "gripper_closed"}``."""
    return {
        "world": simulation.site.world.snapshot(),
        "q_rad": [float(v) for v in simulation.controller.q],
        "gripper_closed": bool(simulation.controller.digital_outputs[1]),
    }


def restore_site(simulation: SimulatedSite, snapshot: dict[str, Any]) -> None:
    """Put the site, the arm and the gripper back as ``snapshot`` has them; before the simulation starts
    (``ValueError`` for another site's)."""
    simulation.site.world.restore(snapshot["world"])
    controller = simulation.controller
    controller.q = np.array(snapshot["q_rad"], dtype=float)
    controller.T_command = controller.T_base_tcp()  # the controller holds the arm where it is
    controller.digital_outputs[1] = bool(snapshot["gripper_closed"])
