"""Monte-Carlo studies of the fixed-wing mission (``gnc-sym montecarlo uav-mission``).

``SWEEPS = {"uav-mission": factory}``: the ``uav-mission`` scenario flown over Dryden gust seeds
(:func:`gnc_sym.derivations.uav_mission.sweep_problem`: a 5 m/s cross wind, moderate gusts
generated inside the compiled step from the parameter ``seed``, drawn per run).
"""
from __future__ import annotations

__all__ = ["SWEEPS", "uav_mission"]


def uav_mission(steps=None):
    """The mission over gust seeds as a :class:`gnc_sym.sweep.SweepProblem`."""
    from gnc_sym.derivations import uav_mission as um

    return um.sweep_problem(steps=steps)


SWEEPS = {"uav-mission": uav_mission}
