"""The rig: connect a back-end, its ports, servo health, jog, torque, the installed mount
and rehearsed faults."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request
from pydantic import Field

from imulab.devices.faults import FAULTS, FaultInjector, NotInjectable
from imulab.devices.ports import PortInfo, PortNotOffered
from imulab.devices.registry import rig_kinds
from imulab.server.responses import (
    Disconnected,
    Faults,
    PortView,
    RigCalibrationEntry,
    RigHealth,
    Rigs,
)
from imulab.server.routes.common import Body, app_state
from imulab.server.state import AppState
from imulab.service.rig_answers import (
    InstalledMount,
    JogGoal,
    RigDescription,
    ServoHealth,
    Torque,
)

router = APIRouter(prefix="/api")


class ConnectRequest(Body):
    kind: Annotated[str, Field(max_length=64)] = "sim"
    seed: Annotated[int, Field(ge=0, lt=2**32, description="simulated part")] = 0
    speed: Annotated[float, Field(ge=0.01, le=1000, description="simulated clock speed")] = 1.0
    servo_port: Annotated[str | None, Field(max_length=300, description="real rig")] = None
    imu_port: Annotated[str | None, Field(max_length=300, description="real rig")] = None


@router.get("/rigs")
def rigs(request: Request) -> Rigs:
    """The back-ends this server offers, its rig config and name, and the connected rig."""
    state = app_state(request)
    session = state.session
    return Rigs(
        kinds=rig_kinds(),
        config=state.rig_config,
        connected=session.describe() if session is not None else None,
        rig_name=state.rig_name,
    )


def offered_ports(state: AppState) -> list[PortInfo]:
    """The rig config's ports first, then the machine's serial ports with stable names, and
    the connected emulated rig's pseudo-terminals: the only ports a client may connect."""
    from imulab.devices.ports import available_ports

    rig = state.session.describe() if state.session is not None else None
    ptys = rig.ports if rig is not None and rig.kind == "emulated" else None
    ports_config = state.rig_config.ports
    configured = [
        PortInfo(
            device=port,
            stable_name=port,
            description=f"the rig config's {name} port",
            serial_number=None,
            kind="configured",
        )
        for name, port in (("servo", ports_config.servos), ("IMU", ports_config.imu))
        if port
    ]
    return configured + available_ports(ptys.model_dump() if ptys is not None else None)


def check_offered(requested: dict[str, str], offered: list[PortInfo]) -> None:
    """Refuse a port the server does not offer, whatever it is: the answer is the same for
    a device, a file or nothing at all, so it tells a client nothing about the machine."""
    names = {p.device for p in offered} | {p.stable_name for p in offered}
    for role, port in requested.items():
        if port not in names:
            listed = ", ".join(sorted({p.stable_name for p in offered})) or "none"
            raise PortNotOffered(
                f"{role} port {port[:100]!r} is not a serial port this server offers; "
                f"offered: {listed} (GET /api/ports)"
            )


@router.get("/ports")
def ports(request: Request) -> list[PortView]:
    """The serial ports a `real` connect may use (see `offered_ports`)."""
    return [
        PortView.model_validate(p, from_attributes=True) for p in offered_ports(app_state(request))
    ]


@router.post("/rig/connect")
def connect(body: ConnectRequest, request: Request) -> RigDescription:
    ports = {
        name: port
        for name, port in (("servos", body.servo_port), ("imu", body.imu_port))
        if port is not None
    }
    state = app_state(request)
    if ports:
        if body.kind != "real":
            raise PortNotOffered(f"ports are chosen for a real rig only, not for {body.kind!r}")
        check_offered(ports, offered_ports(state))
    return state.connect(body.kind, body.seed, body.speed, ports).describe()


@router.post("/rig/disconnect")
def disconnect(request: Request) -> Disconnected:
    app_state(request).disconnect()
    return Disconnected(status="disconnected")


class JogRequest(Body):
    q1_deg: Annotated[float, Field(ge=-360, le=360)]
    q2_deg: Annotated[float, Field(ge=-360, le=360)]


class TorqueRequest(Body):
    enabled: bool


@router.get("/rig/health")
def rig_health(request: Request) -> ServoHealth:
    """Per joint: temperature (°C), voltage (V), load (signed share of the limit), angle (°)."""
    return app_state(request).require_session().servo_health()


@router.post("/rig/jog")
def rig_jog(body: JogRequest, request: Request) -> JogGoal:
    """Move the joints to (q1, q2), degrees, within their limits; refused during a sweep."""
    return app_state(request).require_session().jog(body.q1_deg, body.q2_deg)


@router.post("/rig/torque")
def rig_torque(body: TorqueRequest, request: Request) -> Torque:
    """Torque on or off on both servos (off: the arm moves freely by hand)."""
    return app_state(request).require_session().set_torque(body.enabled)


class MountRequest(Body):
    mount: Annotated[int, Field(ge=0, le=64)]


@router.get("/rig/mount")
def installed_mount(request: Request) -> InstalledMount:
    """The mount the IMU is on now (remount confirmations and declarations set it)."""
    return app_state(request).require_session().installed()


@router.post("/rig/mount")
def declare_mount(body: MountRequest, request: Request) -> InstalledMount:
    """Declare the mount the IMU is on (remounted by hand); refused during a sweep."""
    session = app_state(request).require_session()
    return session.declare_mount(body.mount)


@router.get("/rig/calibration")
def rig_calibration(
    request: Request,
    rig: Annotated[str | None, Query(max_length=300, description="a rig key")] = None,
) -> RigHealth:
    """The rig's own calibration and its history: the connected rig's unless `rig` names
    one (as runs name it: rig name / back-end)."""
    state = app_state(request)
    key = rig if rig is not None else state.require_session().rig_key
    history = [
        RigCalibrationEntry.model_validate(r, from_attributes=True)
        for r in state.storage.rig_calibrations(key)
    ]
    latest = history[-1] if history else None
    return RigHealth(
        rig=key,
        latest=latest,
        history=history,
        drift=latest.calibration.drift if latest is not None else [],
    )


class FaultRequest(Body):
    fault: Annotated[str, Field(max_length=32, description=", ".join(FAULTS))]


def _injector(request: Request) -> FaultInjector:
    backend = app_state(request).require_session().backend
    if not isinstance(backend, FaultInjector):
        raise NotInjectable(
            f"the {backend.name} rig's faults are real ones: only a simulated or emulated rig "
            "can rehearse them"
        )
    return backend


@router.get("/rig/faults")
def rig_faults(request: Request) -> Faults:
    """The faults this rig can rehearse (name → what happens) and those set now."""
    backend = app_state(request).require_session().backend
    if not isinstance(backend, FaultInjector):
        return Faults(available={}, active=[])
    return Faults(available=FAULTS, active=backend.active_faults())


@router.post("/rig/faults")
def inject_fault(body: FaultRequest, request: Request) -> Faults:
    """Make a simulated or emulated rig misbehave now (a sweep pauses with the fault's
    reason, as it would on hardware); allowed during a sweep, that is the point."""
    injector = _injector(request)
    injector.inject_fault(body.fault)
    return Faults(available=FAULTS, active=injector.active_faults())


@router.delete("/rig/faults")
def clear_faults(request: Request) -> Faults:
    """Clear every injected fault (then Resume a paused sweep)."""
    injector = _injector(request)
    injector.clear_faults()
    return Faults(available=FAULTS, active=injector.active_faults())
