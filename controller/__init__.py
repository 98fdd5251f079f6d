"""The ABB controller interface: RAPID export of a joint trajectory and live EGM streaming with supervision.

A layer of its own, above ``robots`` and below the application (``mooring``), that knows nothing of the
mooring task: it imports only ``robots``, the shared ``configkit`` and ``clikit``, and libraries
(``tests/test_layers.py``), so any ABB user can take it on its own.

Modules, one idea each: ``config`` (``ControllerConfig``), ``errors``, ``egm_schema`` (the EGM protobuf
messages, built from the field numbers), ``knots`` (decimation to MoveAbsJ knots), ``rapid`` (the module
writer), ``tool`` (the TCP in the flange frame, from the arm's kinematics), ``rapid_read``
(``python -m controller.rapid_read``: a parser that reads a module back), ``setpoints`` (a trajectory in the
controller's units), ``supervision`` (state, tracking and timing checks; the stream report), ``streamer``
(the EGM sensor), ``sim`` (``python -m controller.sim``: a loopback controller simulator), ``bench``
(``python -m controller.bench``: cycle-timing statistics). The controller-side RAPID program for EGM is
``robotware/MooringEGM.mod`` (a RobotWare program, not Python). ``mooring.controller_link`` is the hook
that gives ``mooring.plan`` its ``--rapid`` and ``--egm`` options.
"""
