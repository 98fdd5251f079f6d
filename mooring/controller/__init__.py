"""The link to the ABB controller: RAPID export of a verified plan and live EGM streaming with supervision.

Modules, one idea each: ``config`` (``ControllerConfig``), ``errors``, ``egm_schema`` (the EGM protobuf
messages, built from the field numbers), ``knots`` (decimation to MoveAbsJ knots), ``rapid`` (the module
writer), ``rapid_read`` (a parser that reads a module back), ``setpoints`` (the plan in the controller's
units), ``supervision`` (state, tracking and timing checks; the stream report), ``streamer`` (the EGM
sensor), ``sim`` (``python -m mooring.controller.sim``: a loopback controller simulator), ``bench``
(``python -m mooring.controller.bench``: cycle-timing statistics), ``cli`` (the hook of ``mooring.plan``).
The controller-side RAPID program for EGM is ``robotware/MooringEGM.mod`` (a RobotWare program, not Python).
"""
