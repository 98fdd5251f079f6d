"""The mooring cell: the closed loop on a moving ship (issue 13).

    frames (sim / PCD folder / ROS 2 bag) --perception--> measurements in the base frame (joints at the
    columns' time) --tracker (Kalman, gated)--> predicted bollard --every 4 ms: Ruckig + IK + checks-->
    setpoints (dry run or EGM)

Modules, one idea each: ``config`` (typed settings), ``ship`` (the base frame's motion relative to the
quay: the truth), ``tracker`` (the constant-velocity Kalman filter with Mahalanobis gating),
``checks`` (per-sample limits, eye clearance and collisions), ``motion`` (the online phases and Ruckig),
``sensor`` (the simulated lidar on the moving arm), ``sources`` (PCD folders and ROS 2 bags), ``sinks``
(where setpoints go), ``run`` (the cell's event loop), ``log`` (the ``--json`` log), ``view`` (the log
animated in the preview: ``python -m mooring.cell.view``), ``study`` and ``bench``. Entry point:
``python -m mooring.cell``.
"""
