"""Bollard perception: the paper's 3DFM and MFCM on organised Ouster scans.

Entry point: ``perception.pipeline.BollardPerception.from_config(config, calibration).detect(scan, method)``
-> ``perception.types.Detection`` (found, p_lidar [m], normal, pose, fit figures, sigma [m], reason).

Modules: ``io`` (PCD read/write), ``scan`` (the organised ``Scan``), ``config`` (typed settings),
``model`` (the bollard from CAD), ``template`` (3DFM's CAD template, MFCM's calibration template),
``detect`` (the per-frame steps), ``icp`` and ``_kernels`` (registration, compiled loops),
``calibrate`` (``python -m perception.calibrate``), ``bench`` (``python -m perception.bench``),
``sim`` (a ray-cast OS-1-64 for tests), ``stats`` / ``evaluate`` / ``evaluation`` (the paper's Section V:
``python -m perception.evaluate``).
"""
