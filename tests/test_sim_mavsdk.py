"""A MAVSDK 4.x client flies the simulator's PX4 and ArduPilot personalities unchanged.

How the native MAVSDK 4.x Python binding works (read from mavsdk 4.1.0 in site-packages):

- Connection. ``from mavsdk.asyncio import Mavsdk, Configuration, ComponentType``;
  ``Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))`` embeds
  the C++ core through ctypes (no mavsdk_server process) and identifies itself as sysid 245,
  compid 190. ``async with`` calls ``destroy()`` at the end. ``await
  sdk.add_any_connection("udpout://127.0.0.1:PORT")`` returns a handle; MAVSDK sends its own
  HEARTBEAT first, which is how a vehicle that answers "every peer that has sent to it" finds it.
  ``udpin://127.0.0.1:PORT`` listens instead (a vehicle started with ``--out-base`` sends to it).
- Discovery. ``first_autopilot(timeout_s)`` returns the first autopilot System (or None);
  for several systems on one link ``on_new_system()`` (an async generator that yields once
  per new system) plus ``get_systems()``; ``System.get_system_id()``, ``is_connected()``,
  ``autopilot_type()``. A system is "connected" while HEARTBEATs from compid 1 arrive.
- Plugins are built on a system, not attributes of it: ``ActionAsync(system)``,
  ``OffboardAsync(system)``, ``TelemetryAsync(system)`` from ``mavsdk.asyncio.plugins.<name>``.
  Blocking calls run in the default thread executor; a failure raises ``ActionError`` /
  ``OffboardError`` / ``TelemetryError`` whose ``.result`` is the result enum.
- Telemetry. ``subscribe_<topic>()`` (position, home, health, health_all_ok, armed, in_air,
  landed_state, flight_mode, position_velocity_ned, ...) are async generators fed from
  MAVSDK's callback thread; closing one unsubscribes. ``<topic>()`` returns the last value
  without waiting. ``set_rate_<topic>(hz)`` sends MAV_CMD_SET_MESSAGE_INTERVAL: position ->
  GLOBAL_POSITION_INT, position_velocity_ned -> LOCAL_POSITION_NED, home -> HOME_POSITION,
  landed_state / in_air -> EXTENDED_SYS_STATE, gps_info -> GPS_RAW_INT, health -> SYS_STATUS.
  ArduPilot streams nothing until asked, so an ArduPilot client must call these (without
  ``set_rate_health`` it never learns health_all_ok); PX4 streams by default.
- Action. ``arm()`` (COMMAND_LONG 400), ``takeoff()`` (PX4: NAV_TAKEOFF with NaN params, the
  vehicle's default altitude; ArduPilot: switch to GUIDED, then NAV_TAKEOFF param7 =
  ``get_takeoff_altitude()``, 2 m unless ``set_takeoff_altitude``), ``land()`` (NAV_LAND),
  ``disarm()``.
- Offboard. ``set_velocity_ned(VelocityNedYaw(north, east, down, yaw_deg))`` must come before
  ``start()`` (else NO_SETPOINT_SET); ``start()`` streams the setpoint at 20 Hz and switches to
  OFFBOARD (PX4) or GUIDED (ArduPilot; MAVSDK reports it as FlightMode.OFFBOARD); ``stop()``
  switches to Hold (PX4 AUTO.LOITER, ArduCopter LOITER), reported as FlightMode.HOLD.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
import time
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass
from typing import Any, TypeVar

import pytest

mavsdk = pytest.importorskip("mavsdk")
pytest.importorskip("sim_bridge.cli")

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, System  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError, ActionResult  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw, VelocityNedYaw  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync, ParamError, ParamResult  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402

from sim_bridge.launch import SimProcess, SimStartError  # noqa: E402

pytestmark = pytest.mark.integration

T = TypeVar("T")

STARTUP_TIMEOUT_S = 20.0
FLIGHT_TIMEOUT_S = 120.0


# --------------------------------------------------------------------------- simulator process


@contextlib.contextmanager
def running_sim(*args: str, timeout_s: float = STARTUP_TIMEOUT_S) -> Iterator[SimProcess]:
    """Start ``python -m sim_bridge ARGS`` on 127.0.0.1 (sim_bridge.launch; ``ports``: by sysid), stop it at exit."""
    try:
        sim = SimProcess(list(args), report=False, new_session=True, ready_timeout_s=timeout_s)
    except SimStartError as exc:
        raise AssertionError(f"sim-bridge: {exc}") from None
    with sim:
        yield sim


# --------------------------------------------------------------------------- awaiting telemetry


async def first_match(stream: AsyncIterator[T], pred: Callable[[T], bool], timeout_s: float, what: str) -> T:
    """The first item of ``stream`` for which ``pred`` holds, or AssertionError after timeout_s."""
    last: Any = "nothing received"
    try:
        async with asyncio.timeout(timeout_s):
            async for item in stream:
                last = item
                if pred(item):
                    return item
    except TimeoutError:
        pass
    finally:
        await stream.aclose()  # type: ignore[attr-defined]
    raise AssertionError(f"no {what} within {timeout_s} s; last: {last}")


async def wait_systems(sdk: Mavsdk, sysids: set[int], timeout_s: float) -> dict[int, System]:
    """Discovered autopilot systems by sysid, once all of ``sysids`` are connected."""
    found: dict[int, System] = {}

    async def scan() -> bool:
        for system in await sdk.get_systems():
            sysid = await system.get_system_id()
            if sysid in sysids and await system.is_connected():
                found.setdefault(sysid, system)
        return set(found) == sysids

    changed = asyncio.Event()

    async def watch() -> None:
        async for _ in sdk.on_new_system():
            changed.set()

    watcher = asyncio.create_task(watch())
    try:
        async with asyncio.timeout(timeout_s):
            while not await scan():
                changed.clear()
                with contextlib.suppress(TimeoutError):  # re-scan: "connected" may lag discovery
                    await asyncio.wait_for(changed.wait(), 0.5)
    except TimeoutError:
        raise AssertionError(f"systems {sorted(sysids - set(found))} not connected within {timeout_s} s") from None
    finally:
        watcher.cancel()
    return found


def ned_distance_m(a: Any, b: Any) -> tuple[float, float, float]:
    """(north, east, down) displacement in metres from PositionNed a to b."""
    return b.north_m - a.north_m, b.east_m - a.east_m, b.down_m - a.down_m


# --------------------------------------------------------------------------- one vehicle's flight


@dataclass
class Vehicle:
    """The MAVSDK plugins of one system."""

    sysid: int
    system: System
    action: ActionAsync
    offboard: OffboardAsync
    telemetry: TelemetryAsync

    @classmethod
    def of(cls, sysid: int, system: System) -> Vehicle:
        return cls(sysid, system, ActionAsync(system), OffboardAsync(system), TelemetryAsync(system))


async def request_ardupilot_streams(v: Vehicle) -> None:
    """What an ArduPilot MAVSDK client must do: ask for every stream it uses."""
    tel = v.telemetry
    await tel.set_rate_position(10.0)
    await tel.set_rate_position_velocity_ned(10.0)
    await tel.set_rate_home(1.0)
    await tel.set_rate_landed_state(2.0)
    await tel.set_rate_gps_info(1.0)
    await tel.set_rate_health(1.0)  # SYS_STATUS: health bits and pre-arm state
    await tel.set_rate_attitude_euler(5.0)


async def prepare(v: Vehicle, personality: str) -> None:
    """Connected vehicle -> sees position, home and health_all_ok."""
    if personality == "ardupilot":
        await request_ardupilot_streams(v)
    tel = v.telemetry
    # ArduPilot sends lat = lon = 0 until it has a position (as the real one does): a client waits for a real one
    pos = await first_match(
        tel.subscribe_position(),
        lambda p: math.isfinite(p.latitude_deg) and (p.latitude_deg, p.longitude_deg) != (0.0, 0.0),
        10.0,
        "position off null island",
    )
    assert -90.0 <= pos.latitude_deg <= 90.0 and -180.0 <= pos.longitude_deg <= 180.0
    home = await first_match(tel.subscribe_home(), lambda h: math.isfinite(h.latitude_deg), 15.0, "home")
    assert abs(home.latitude_deg - pos.latitude_deg) < 1e-3 and abs(home.longitude_deg - pos.longitude_deg) < 1e-3
    await first_match(tel.subscribe_health_all_ok(), bool, 20.0, "health_all_ok")
    health = await tel.health()
    assert health.is_global_position_ok and health.is_home_position_ok and health.is_armable


async def arm_and_take_off(v: Vehicle, min_alt_m: float = 1.5) -> None:
    tel = v.telemetry
    await v.action.arm()
    await first_match(tel.subscribe_armed(), bool, 5.0, "armed")
    await v.action.takeoff()
    await first_match(tel.subscribe_in_air(), bool, 10.0, "in_air")
    await first_match(
        tel.subscribe_position(), lambda p: p.relative_altitude_m >= min_alt_m, 20.0, f"altitude >= {min_alt_m} m"
    )


async def fly_offboard(
    v: Vehicle, vel_ned_m_s: tuple[float, float, float], distance_m: float, fly_back: bool = False
) -> None:
    """Offboard velocity control moves the vehicle as commanded (then, with ``fly_back``, a
    position setpoint in the vehicle's local NED frame takes it back), and stop() holds it."""
    tel = v.telemetry
    north, east, down = vel_ned_m_s
    speed_m_s = math.hypot(north, east, down)
    await v.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    await v.offboard.start()
    await first_match(tel.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 5.0, "flight mode OFFBOARD")
    assert await v.offboard.is_active()
    await v.offboard.set_velocity_ned(VelocityNedYaw(north, east, down, 0.0))

    def close_to_command(pv: Any) -> bool:
        vel = pv.velocity
        return math.hypot(vel.north_m_s - north, vel.east_m_s - east, vel.down_m_s - down) < 0.3

    start = await first_match(tel.subscribe_position_velocity_ned(), close_to_command, 10.0, "commanded velocity")
    t0 = time.monotonic()

    def travelled(pv: Any) -> bool:
        return math.dist((0, 0, 0), ned_distance_m(start.position, pv.position)) >= distance_m

    travel_timeout_s = 3.0 * distance_m / speed_m_s + 5.0
    end = await first_match(tel.subscribe_position_velocity_ned(), travelled, travel_timeout_s, "travel")
    elapsed_s = time.monotonic() - t0
    dn, de, dd = ned_distance_m(start.position, end.position)
    moved_m = math.hypot(dn, de, dd)
    # Direction: the displacement is parallel to the command (cosine close to 1).
    cos = (dn * north + de * east + dd * down) / (moved_m * speed_m_s)
    assert cos > 0.98, f"moved ({dn:.2f}, {de:.2f}, {dd:.2f}) m for command {vel_ned_m_s}"
    # Size: at the commanded speed in real time (wall clock, telemetry at 10 Hz).
    assert 0.8 * speed_m_s < moved_m / elapsed_s < 1.2 * speed_m_s, f"{moved_m:.1f} m in {elapsed_s:.2f} s"
    last = end.position
    if fly_back:  # LOCAL_NED position target = the LOCAL_POSITION_NED where the leg began
        target = start.position
        await v.offboard.set_position_ned(PositionNedYaw(target.north_m, target.east_m, target.down_m, 0.0))

        def arrived(pv: Any) -> bool:
            vel = pv.velocity
            return (
                math.dist((0, 0, 0), ned_distance_m(target, pv.position)) < 0.3
                and math.hypot(vel.north_m_s, vel.east_m_s, vel.down_m_s) < 0.2
            )

        back = await first_match(tel.subscribe_position_velocity_ned(), arrived, 20.0, "return by position setpoint")
        assert await tel.flight_mode() == FlightMode.OFFBOARD
        last = back.position

    await v.offboard.stop()
    await first_match(tel.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 5.0, "flight mode HOLD")
    still = await first_match(
        tel.subscribe_position_velocity_ned(),
        lambda pv: math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s, pv.velocity.down_m_s) < 0.2,
        10.0,
        "hover after offboard stop",
    )
    # Held in place: a few metres of braking, not drifting on with the old command.
    drift = ned_distance_m(last, still.position)
    assert math.dist((0, 0, 0), drift) < 3.0 * speed_m_s, f"drifted {drift} m after stop"


async def land_and_disarm(v: Vehicle, personality: str) -> None:
    tel = v.telemetry
    await v.action.land()
    await first_match(tel.subscribe_flight_mode(), lambda m: m == FlightMode.LAND, 5.0, "flight mode LAND")
    await first_match(tel.subscribe_in_air(), lambda air: not air, 40.0, "touchdown")
    await first_match(tel.subscribe_armed(), lambda armed: not armed, 15.0, "disarm after landing")
    pos = await tel.position()
    # PX4's relative_altitude_m is measured from a HOME altitude that PX4 keeps moving (up to 1.9 m) and carries the
    # vertical estimate's drift: only the touchdown above says it landed. ArduPilot's estimate is good to 1 cm.
    if personality == "ardupilot":
        assert abs(pos.relative_altitude_m) < 0.5, f"landed at {pos.relative_altitude_m} m above home"


@contextlib.asynccontextmanager
async def mavsdk_client(port: int, listen: bool = False) -> AsyncIterator[Mavsdk]:
    """MAVSDK sending to a vehicle port (udpout), or listening on 127.0.0.1:port (udpin, PX4 SITL style)."""
    url = f"udpin://127.0.0.1:{port}" if listen else f"udpout://127.0.0.1:{port}"
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
        await sdk.add_any_connection(url)
        yield sdk


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(coro: Any, timeout_s: float = FLIGHT_TIMEOUT_S) -> Any:
    async def bounded() -> Any:
        async with asyncio.timeout(timeout_s):
            return await coro

    return asyncio.run(bounded())


# --------------------------------------------------------------------------- tests


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_mavsdk_full_flight(personality: str) -> None:
    """connect, position, home, health_all_ok, arm, takeoff, offboard velocity and position, hold, land, disarm."""

    async def flight(port: int) -> None:
        async with mavsdk_client(port) as sdk:
            system = (await wait_systems(sdk, {1}, 10.0))[1]
            expected = {"px4": "PX4", "ardupilot": "ARDUPILOT"}[personality]
            assert (await system.autopilot_type()).name.upper() == expected
            v = Vehicle.of(1, system)
            await prepare(v, personality)
            # the first finite sample: the getter's value is NaN until LOCAL_POSITION_NED has come
            sample = await first_match(
                v.telemetry.subscribe_position_velocity_ned(),
                lambda p: math.isfinite(p.position.north_m),
                10.0,
                "a local position",
            )
            local = sample.position
            assert 20.0 - 0.5 <= math.hypot(local.north_m, local.east_m) <= 40.0 + 0.5, "not relative to the origin"
            await arm_and_take_off(v)
            await fly_offboard(v, (2.0, -1.0, 0.0), distance_m=5.0, fly_back=True)
            await land_and_disarm(v, personality)

    # Home and EKF origin 20..40 m from the spawn point: the local frame is the vehicle's own.
    args = (
        "--vehicles",
        "1",
        "--base-port",
        "0",
        "--personality",
        personality,
        "--ready-after-s",
        "2",
        "--home-spread-m",
        "40",
    )
    with running_sim(*args) as sim:
        assert set(sim.ports) == {1}
        run(flight(sim.ports[1]))
        assert sim.proc.poll() is None, "simulator died during the flight"


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_mavsdk_arm_refused_before_ready(personality: str) -> None:
    """Before the vehicle is ready MAVSDK sees health not ok and arming is denied, not ignored.

    MAVSDK listens here on 127.0.0.1 and the simulator sends to it (``--out-base``), as PX4
    SITL sends to its offboard API port.
    """

    async def attempt(port: int) -> None:
        async with mavsdk_client(port, listen=True) as sdk:
            v = Vehicle.of(1, (await wait_systems(sdk, {1}, 10.0))[1])
            if personality == "ardupilot":
                await request_ardupilot_streams(v)
            await first_match(v.telemetry.subscribe_position(), lambda p: True, 10.0, "position")
            assert not await v.telemetry.health_all_ok()
            texts = v.telemetry.subscribe_status_text()
            reason = asyncio.create_task(first_match(texts, lambda t: True, 5.0, "STATUSTEXT reason"))
            await asyncio.sleep(0)  # one loop turn: the task subscribes before the command goes out
            with pytest.raises(ActionError) as err:
                await v.action.arm()
            text = (await reason).text
            assert "arm" in text.lower() or "preflight" in text.lower(), text
            # ArduCopter answers MAV_RESULT_FAILED, PX4 TEMPORARILY_REJECTED (MAVSDK: COMMAND_DENIED).
            expected = {"ardupilot": ActionResult.FAILED, "px4": ActionResult.COMMAND_DENIED}[personality]
            assert err.value.result == expected
            assert not await v.telemetry.armed()

    api_port = free_udp_port()
    with running_sim(
        "--vehicles",
        "1",
        "--base-port",
        "0",
        "--personality",
        personality,
        "--ready-after-s",
        "60",
        "--out-base",
        str(api_port),
    ):
        run(attempt(api_port), timeout_s=40.0)


@pytest.mark.parametrize(
    ("personality", "sysid_param", "float_param", "new_value"),
    [("ardupilot", "SYSID_THISMAV", "FS_GCS_TIMEOUT", 7.5), ("px4", "MAV_SYS_ID", "COM_OF_LOSS_T", 2.5)],
)
def test_mavsdk_parameters(personality: str, sysid_param: str, float_param: str, new_value: float) -> None:
    """MAVSDK's parameter client (PX4: int32 bytewise in the float, ArduPilot: cast) reads and sets."""

    async def params(port: int) -> None:
        async with mavsdk_client(port) as sdk:
            system = (await wait_systems(sdk, {3}, 10.0))[3]
            param = ParamAsync(system)
            assert await param.get_param_int(sysid_param) == 3
            await param.set_param_float(float_param, new_value)
            assert await param.get_param_float(float_param) == pytest.approx(new_value)
            with pytest.raises(ParamError) as err:  # a real int parameter read as float
                await param.get_param_float(sysid_param)
            assert err.value.result == ParamResult.WRONG_TYPE
            if personality == "px4":  # MAVSDK reads PX4's takeoff altitude from MIS_TAKEOFF_ALT
                assert await ActionAsync(system).get_takeoff_altitude() == pytest.approx(2.5)

    args = ("--vehicles", "3", "--base-port", "0", "--personality", personality, "--ready-after-s", "0")
    with running_sim(*args) as sim:
        run(params(sim.ports[3]), timeout_s=40.0)


def test_mavsdk_ardupilot_streams_nothing_until_asked() -> None:
    """As on a real ArduCopter, a MAVSDK client that sets no rates gets no position, then gets one."""

    async def attempt(port: int) -> None:
        async with mavsdk_client(port) as sdk:
            v = Vehicle.of(1, (await wait_systems(sdk, {1}, 10.0))[1])
            with pytest.raises(AssertionError, match="no position"):
                await first_match(v.telemetry.subscribe_position(), lambda p: True, 3.0, "position")
            await v.telemetry.set_rate_position(10.0)
            await first_match(v.telemetry.subscribe_position(), lambda p: True, 2.0, "position after set_rate_position")

    args = ("--vehicles", "1", "--base-port", "0", "--personality", "ardupilot", "--ready-after-s", "0")
    with running_sim(*args) as sim:
        run(attempt(sim.ports[1]), timeout_s=30.0)


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_mavsdk_several_systems_on_one_link(personality: str) -> None:
    """Three vehicles behind one UDP port (a radio or router): MAVSDK discovers each by sysid,
    stream requests and commands reach only the system they target."""
    sysids = {1, 2, 3}
    commands = {1: (1.5, 0.0, 0.0), 2: (0.0, 1.5, 0.0), 3: (-1.5, 0.0, 0.0)}

    async def fleet(port: int) -> None:
        async with mavsdk_client(port) as sdk:
            systems = await wait_systems(sdk, sysids, 15.0)
            vehicles = {sysid: Vehicle.of(sysid, s) for sysid, s in systems.items()}
            await asyncio.gather(*(prepare(v, personality) for v in vehicles.values()))
            # Only vehicle 2 is armed: the arm command must not reach 1 or 3.
            await vehicles[2].action.arm()
            await first_match(vehicles[2].telemetry.subscribe_armed(), bool, 5.0, "vehicle 2 armed")
            assert not await vehicles[1].telemetry.armed() and not await vehicles[3].telemetry.armed()
            await vehicles[2].action.disarm()
            await first_match(vehicles[2].telemetry.subscribe_armed(), lambda a: not a, 5.0, "vehicle 2 disarmed")
            # All three fly, each its own velocity.
            await asyncio.gather(*(arm_and_take_off(v) for v in vehicles.values()))
            await asyncio.gather(*(fly_offboard(v, commands[k], 4.0) for k, v in vehicles.items()))
            await asyncio.gather(*(land_and_disarm(v, personality) for v in vehicles.values()))

    args = (
        "--vehicles",
        "3",
        "--base-port",
        "0",
        "--shared-port",
        "0",
        "--personality",
        personality,
        "--ready-after-s",
        "2",
    )
    with running_sim(*args) as sim:
        ports = set(sim.ports.values())
        assert set(sim.ports) == sysids and len(ports) == 1, sim.ports
        run(fleet(ports.pop()), timeout_s=150.0)
