"""Rope placement planning: a verified, jerk-limited trajectory that lays the rope's eye over the bollard.

Entry point: ``planning.planner.plan_placement(task, robot, q_start, cell, config) -> Plan``.

Modules: ``config`` (typed settings, their defaults and ranges), ``task`` (bollard, task, placement poses),
``keepout`` (where a bollard may be), ``segments`` (Ruckig rest-to-rest segments), ``line`` / ``line_ik``
(straight Cartesian lines), ``assemble`` (one trajectory from pieces), ``verify`` / ``differences`` /
``collision`` / ``obstacles`` (independent checks of the sampled trajectory), ``errors`` (the refusals),
``bench`` (``python -m planning.bench``). Kinematics and inverse kinematics are ``robots``' (``robots.ik``;
its refusals, ``robots.errors.IkError``, reach the planner's callers unchanged).
"""
