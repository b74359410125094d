"""Connection URLs (as MAVSDK 4 takes them) and what a link can carry.

MAVSDK's `add_any_connection` accepts `udpin://HOST:PORT` (listen: PX4 SITL, Wi-Fi bridges),
`udpout://HOST:PORT`, `tcpin://HOST:PORT`, `tcpout://HOST:PORT`, `serial://DEVICE:BAUD` and
`serial_flowcontrol://DEVICE:BAUD` (telemetry radios, USB), and the older `udp://` / `tcp://`.
`parse_url` checks one before MAVSDK sees it, so a typo is an error that says what is accepted, not
a native exception or a silent wait.

The telemetry budget: what the flight asks every vehicle to send (ODOMETRY at the telemetry rate,
plus the messages its telemetry subscriptions need) and what it sends (offboard setpoints, which
MAVSDK repeats at 20 Hz), against a link's capacity. Frame sizes are MAVLink 2's (12 bytes of header
and checksum, unsigned) with the payload lengths of common.xml; PX4 also streams messages of its own
on the link, so the budget must leave half of the capacity free.

The telemetry rate (`telemetry_rate_hz`): ODOMETRY at twice the law's rate, so that a sample stamped at or
just after every tick's time is there however a real PX4 phases its stream, and a late or lost one is
replaced by one half a law period older; when a link cannot carry that (a configured capacity, a radio),
or the ground station would take more than GROUND_ODOMETRY_BUDGET_HZ samples per wall second (a simulator
run faster than real time), the law's own rate (a late or lost sample is then extrapolated from the one a
whole period older; the ticks keep their times either way); when a link cannot carry even that, the gate
refuses with the numbers. The ground station's budget: MAVSDK's Python binding turns each ODOMETRY into
Python objects in its callback thread, about 0.1 ms of CPU each on a 2-core machine (measured: three idle
vehicles at speed 5, the ground station's CPU at 50 and at 100 Hz); three vehicles at 100 Hz and speed 5
are 1500 a second, and MAVSDK then dropped callbacks ("a subscriber is not keeping up") on a loaded machine;
at speed 3 (900 a second) it did too, once, in a CI run, and the law's ticks starved (a median step of two
periods). The budget is 600: SITL at speed 2 or less gets 100 Hz, faster runs the law's rate.

The links: at twice a 50 Hz law one vehicle needs 24.7 kB/s. A cheap Wi-Fi bridge on the autopilot's TELEM
port (ESP8266 at 921,600 baud: 92 kB/s, `[safety] link_bytes_per_s = 92160`) carries that for a vehicle of
its own, and 50 Hz (12.4 kB/s each) for three sharing one bridge; a 57,600 baud radio (5.8 kB/s) carries
neither. UDP and TCP links are taken as unlimited unless `link_bytes_per_s` says what they carry. PX4 may
send less than asked (its per-link MAV_x_RATE): the ticks then extrapolate more often.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from etasmc_sitl.errors import ConfigError

SCHEMES = ("udpin", "udpout", "udp", "tcpin", "tcpout", "tcp", "serial", "serial_flowcontrol")
MAVLINK2_OVERHEAD_B = 12
# payload bytes (common.xml) and the rate (Hz) the flight relies on; ODOMETRY's rate is the telemetry rate
DOWNLINK_MESSAGES = {"ODOMETRY": (233, None), "HEARTBEAT": (9, 1.0), "SYS_STATUS": (43, 1.0),
                     "EXTENDED_SYS_STATE": (2, 1.0), "BATTERY_STATUS": (54, 0.5), "HOME_POSITION": (60, 0.5)}
UPLINK_MESSAGES = {"SET_POSITION_TARGET_LOCAL_NED": (53, 20.0)}     # MAVSDK's offboard repetition
USABLE_FRACTION = 0.5
SERIAL_BITS_PER_BYTE = 10     # 8N1: start + 8 data + stop
TELEMETRY_PER_LAW_TICK = 2    # ODOMETRY samples per law period, when the links carry them
GROUND_ODOMETRY_BUDGET_HZ = 600.0    # ODOMETRY samples per wall second, all vehicles, the ground station takes


@dataclass(frozen=True)
class ConnectionUrl:
    url: str
    scheme: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def is_serial(self) -> bool:
        return self.scheme.startswith("serial")

    @property
    def capacity_bytes_s(self) -> float:
        """What the link carries each way: serial baud / 10; UDP and TCP: not limited here (inf)."""
        return self.baud / SERIAL_BITS_PER_BYTE if self.is_serial else math.inf


def parse_url(url: str, *, check_device: bool = True) -> ConnectionUrl:
    """A MAVSDK connection URL, checked; ConfigError naming what is wrong and what is accepted."""
    accepted = ("accepted: udpin://HOST:PORT, udpout://HOST:PORT, tcpin://HOST:PORT, tcpout://HOST:PORT, "
                "serial://DEVICE:BAUD, serial_flowcontrol://DEVICE:BAUD")
    scheme, sep, rest = url.partition("://")
    if not sep or scheme not in SCHEMES:
        raise ConfigError(f"--connect {url!r}: unknown connection type {scheme + '://' if sep else url!r}; {accepted}")
    if scheme.startswith("serial"):
        device, colon, baud_text = rest.rpartition(":")
        if not colon or not device:
            raise ConfigError(f"--connect {url!r}: expected {scheme}://DEVICE:BAUD (e.g. serial:///dev/ttyACM0:57600)")
        try:
            baud = int(baud_text)
        except ValueError:
            baud = 0
        if not 1200 <= baud <= 12_000_000:
            raise ConfigError(f"--connect {url!r}: baud rate {baud_text!r} is not a number in 1200..12000000")
        if check_device and not os.path.exists(device):
            raise ConfigError(f"--connect {url!r}: no such serial device {device} (is the radio plugged in?)")
        return ConnectionUrl(url, scheme, device=device, baud=baud)
    host, colon, port_text = rest.rpartition(":")
    if not colon:
        raise ConfigError(f"--connect {url!r}: expected {scheme}://HOST:PORT (e.g. udpin://0.0.0.0:14540)")
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not 1 <= port <= 65535:
        raise ConfigError(f"--connect {url!r}: port {port_text!r} is not a number in 1..65535")
    if scheme in ("udpout", "tcpout", "tcp") and not host:
        raise ConfigError(f"--connect {url!r}: {scheme} needs the vehicle's address (HOST:PORT)")
    return ConnectionUrl(url, scheme, host=host, port=port)


def frame_bytes(payload: int) -> int:
    return payload + MAVLINK2_OVERHEAD_B


def telemetry_bytes_s(telemetry_rate_hz: float) -> float:
    """Bytes per second one vehicle sends for this flight (the downlink it relies on)."""
    return sum(frame_bytes(p) * (telemetry_rate_hz if hz is None else hz) for p, hz in DOWNLINK_MESSAGES.values())


def setpoint_bytes_s() -> float:
    return sum(frame_bytes(p) * hz for p, hz in UPLINK_MESSAGES.values())


@dataclass(frozen=True)
class LinkBudget:
    url: str
    vehicles: int
    needed_bytes_s: float       # the busier direction (downlink)
    capacity_bytes_s: float

    @property
    def ok(self) -> bool:
        return self.needed_bytes_s <= USABLE_FRACTION * self.capacity_bytes_s

    def describe(self) -> str:
        cap = "not limited" if math.isinf(self.capacity_bytes_s) else f"{self.capacity_bytes_s:,.0f} B/s"
        return f"{self.url}: {self.vehicles} vehicle(s), needs {self.needed_bytes_s:,.0f} B/s of {cap}"


def link_budgets(urls: list[str], n_vehicles: int, telemetry_rate_hz: float,
                 capacity_override_bytes_s: float = 0.0) -> list[LinkBudget]:
    """One budget per URL. One URL for every vehicle: all share it (a multipoint radio, one Wi-Fi port);
    one URL per vehicle: one each; otherwise shared evenly (stated, not known)."""
    per_url = n_vehicles if len(urls) == 1 else max(1, math.ceil(n_vehicles / len(urls)))
    out = []
    for u in urls:
        parsed = parse_url(u, check_device=False)
        cap = capacity_override_bytes_s or parsed.capacity_bytes_s
        need = per_url * max(telemetry_bytes_s(telemetry_rate_hz), setpoint_bytes_s())
        out.append(LinkBudget(u, per_url, need, cap))
    return out


def ground_station_ok(n_vehicles: int, rate_hz: float, speed: float = 1.0) -> bool:
    """n_vehicles' ODOMETRY at rate_hz of vehicle time, at the simulator's speed factor, within the ground
    station's GROUND_ODOMETRY_BUDGET_HZ samples per wall second."""
    return n_vehicles * rate_hz * speed <= GROUND_ODOMETRY_BUDGET_HZ


def telemetry_rate_hz(urls: list[str], n_vehicles: int, law_rate_hz: float,
                      capacity_override_bytes_s: float = 0.0, *, speed: float = 1.0) -> float:
    """ODOMETRY's rate for a flight (Hz of vehicle time): TELEMETRY_PER_LAW_TICK x the law's rate when every
    link's budget has room for it (no URLs: nothing to judge) and the ground station's (n_vehicles x rate x
    speed samples per wall second within GROUND_ODOMETRY_BUDGET_HZ), else the law's rate (whose link budget
    the gate then judges)."""
    high = TELEMETRY_PER_LAW_TICK * law_rate_hz
    if not ground_station_ok(n_vehicles, high, speed):
        return law_rate_hz
    if not urls or all(b.ok for b in link_budgets(urls, n_vehicles, high, capacity_override_bytes_s)):
        return high
    return law_rate_hz
