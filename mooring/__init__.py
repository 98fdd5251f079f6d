"""The mooring application: perception -> base frame -> rope placement plan -> JSON / preview.

Entry points: ``python -m mooring.plan SCENE.pcd`` (``mooring.plan``), ``mooring.pipeline.MooringPipeline``
(the stages wired for one arm in one cell), ``mooring.config`` (the site's TOML), ``mooring.preview``
(Meshcat, live on 127.0.0.1 or as one HTML page).
"""
