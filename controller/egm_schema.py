"""The EGM message schema (proto2, package ``abb.egm``), built at import from its field numbers.

Written from the published field numbers (``../shared/docs/abb-controller-facts.md``), not from another
project's generated code: a ``FileDescriptorProto`` is assembled here and the message classes come from
:func:`google.protobuf.message_factory.GetMessageClasses`. Only the messages and fields this stack reads or
writes are declared; a controller's other fields (test signals, measured force, path correction, RAPID data)
are skipped by the parser as unknown fields. Every field is declared ``optional`` so that a missing field
becomes our own refusal naming it, not a decode error. Units on the wire: joints [deg], speeds [deg/s],
positions [mm], ``EgmHeader.tm`` [ms].
"""

from __future__ import annotations

from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

PACKAGE = "abb.egm"

_F = descriptor_pb2.FieldDescriptorProto
_OPT = _F.LABEL_OPTIONAL
_REP = _F.LABEL_REPEATED

# (name, number, label, type, type_name for messages/enums)
_MESSAGES: dict[str, list[tuple[str, int, int, int, str]]] = {
    "EgmHeader": [
        ("seqno", 1, _OPT, _F.TYPE_UINT32, ""),
        ("tm", 2, _OPT, _F.TYPE_UINT32, ""),
        ("mtype", 3, _OPT, _F.TYPE_ENUM, ".abb.egm.EgmHeader.MessageType"),
    ],
    "EgmCartesian": [
        ("x", 1, _OPT, _F.TYPE_DOUBLE, ""),
        ("y", 2, _OPT, _F.TYPE_DOUBLE, ""),
        ("z", 3, _OPT, _F.TYPE_DOUBLE, ""),
    ],
    "EgmQuaternion": [
        ("u0", 1, _OPT, _F.TYPE_DOUBLE, ""),
        ("u1", 2, _OPT, _F.TYPE_DOUBLE, ""),
        ("u2", 3, _OPT, _F.TYPE_DOUBLE, ""),
        ("u3", 4, _OPT, _F.TYPE_DOUBLE, ""),
    ],
    "EgmPose": [
        ("pos", 1, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmCartesian"),
        ("orient", 2, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmQuaternion"),
    ],
    "EgmClock": [
        ("sec", 1, _OPT, _F.TYPE_UINT64, ""),
        ("usec", 2, _OPT, _F.TYPE_UINT64, ""),
    ],
    "EgmJoints": [("joints", 1, _REP, _F.TYPE_DOUBLE, "")],
    "EgmFeedBack": [
        ("joints", 1, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmJoints"),
        ("cartesian", 2, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmPose"),
        ("externalJoints", 3, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmJoints"),
        ("time", 4, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmClock"),
    ],
    "EgmPlanned": [
        ("joints", 1, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmJoints"),
        ("cartesian", 2, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmPose"),
        ("externalJoints", 3, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmJoints"),
        ("time", 4, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmClock"),
    ],
    "EgmSpeedRef": [
        ("joints", 1, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmJoints"),
        ("externalJoints", 3, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmJoints"),
    ],
    "EgmMotorState": [("state", 1, _OPT, _F.TYPE_ENUM, ".abb.egm.EgmMotorState.MotorStateType")],
    "EgmMCIState": [("state", 1, _OPT, _F.TYPE_ENUM, ".abb.egm.EgmMCIState.MCIStateType")],
    "EgmRapidCtrlExecState": [
        ("state", 1, _OPT, _F.TYPE_ENUM, ".abb.egm.EgmRapidCtrlExecState.RapidCtrlExecStateType")
    ],
    "EgmRobot": [
        ("header", 1, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmHeader"),
        ("feedBack", 2, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmFeedBack"),
        ("planned", 3, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmPlanned"),
        ("motorState", 4, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmMotorState"),
        ("mciState", 5, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmMCIState"),
        ("mciConvergenceMet", 6, _OPT, _F.TYPE_BOOL, ""),
        ("rapidExecState", 8, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmRapidCtrlExecState"),
        ("utilizationRate", 10, _OPT, _F.TYPE_DOUBLE, ""),
        ("moveIndex", 11, _OPT, _F.TYPE_UINT32, ""),
    ],
    "EgmSensor": [
        ("header", 1, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmHeader"),
        ("planned", 2, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmPlanned"),
        ("speedRef", 3, _OPT, _F.TYPE_MESSAGE, ".abb.egm.EgmSpeedRef"),
    ],
}

# message -> (enum name, [(value name, number)])
_ENUMS: dict[str, tuple[str, list[tuple[str, int]]]] = {
    "EgmHeader": (
        "MessageType",
        [
            ("MSGTYPE_UNDEFINED", 0),
            ("MSGTYPE_COMMAND", 1),
            ("MSGTYPE_DATA", 2),
            ("MSGTYPE_CORRECTION", 3),
            ("MSGTYPE_PATH_CORRECTION", 4),
        ],
    ),
    "EgmMotorState": ("MotorStateType", [("MOTORS_UNDEFINED", 0), ("MOTORS_ON", 1), ("MOTORS_OFF", 2)]),
    "EgmMCIState": (
        "MCIStateType",
        [("MCI_UNDEFINED", 0), ("MCI_ERROR", 1), ("MCI_STOPPED", 2), ("MCI_RUNNING", 3)],
    ),
    "EgmRapidCtrlExecState": (
        "RapidCtrlExecStateType",
        [("RAPID_UNDEFINED", 0), ("RAPID_STOPPED", 1), ("RAPID_RUNNING", 2)],
    ),
}

# The enum numbers the rest of the package uses, by name.
MSGTYPE_DATA = 2
MSGTYPE_CORRECTION = 3
MOTORS_ON, MOTORS_OFF = 1, 2
MCI_ERROR, MCI_STOPPED, MCI_RUNNING = 1, 2, 3
RAPID_UNDEFINED, RAPID_STOPPED, RAPID_RUNNING = 0, 1, 2


def file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    """The schema as a ``FileDescriptorProto`` (``egm.proto``, proto2, package ``abb.egm``)."""
    fd = descriptor_pb2.FileDescriptorProto(name="mooring_egm.proto", package=PACKAGE, syntax="proto2")
    for name, fields in _MESSAGES.items():
        msg = fd.message_type.add(name=name)
        for fname, number, label, ftype, type_name in fields:
            f = msg.field.add(name=fname, number=number, label=label, type=ftype)
            if type_name:
                f.type_name = type_name
        if name in _ENUMS:
            enum_name, values = _ENUMS[name]
            enum = msg.enum_type.add(name=enum_name)
            for vname, vnum in values:
                enum.value.add(name=vname, number=vnum)
    return fd


def _classes() -> dict[str, Any]:
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file_descriptor())
    descriptor = pool.FindFileByName("mooring_egm.proto")
    made = message_factory.GetMessageClassesForFiles([descriptor.name], pool)
    return {name: made[f"{PACKAGE}.{name}"] for name in _MESSAGES}


_CLASSES = _classes()
EgmRobot: Any = _CLASSES["EgmRobot"]
EgmSensor: Any = _CLASSES["EgmSensor"]
EgmHeader: Any = _CLASSES["EgmHeader"]
