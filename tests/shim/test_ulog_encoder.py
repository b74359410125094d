"""The ULog encoder against PX4's own reader (pyulog) and its `ulog_info` tool: every topic, field, info,
parameter and logged message read back exactly; pyulog's writer re-encodes our file to the same content."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.shim.ulog import Field, Format, LogLevel, UlogEncoder, header

ATT = Format("vehicle_attitude", (Field("uint64_t", "timestamp"), Field("float", "q", 4), Field("uint8_t", "quat_reset_counter")))
EVERY = Format("every_type", (
    Field("uint64_t", "timestamp"), Field("int8_t", "i8"), Field("uint8_t", "u8"), Field("int16_t", "i16"),
    Field("uint16_t", "u16"), Field("int32_t", "i32"), Field("uint32_t", "u32"), Field("int64_t", "i64"),
    Field("double", "f64"), Field("bool", "flag"), Field("float", "arr", 3), Field("char", "label", 6)))


def _write(path: Path) -> None:
    enc = UlogEncoder([ATT, EVERY])
    out = [enc.begin(1_000, {"sys_name": "PX4", "ver_hw": "ETASMC_SITL", "ver_sw_release": (0x010F00FF, "uint32_t"),
                             "time_ref_utc": 0},
                     [("COM_OF_LOSS_T", 1.5, False), ("COM_OBL_RC_ACT", 5, True)])]
    out.append(enc.subscribe("vehicle_attitude"))
    out.append(enc.subscribe("every_type"))
    for k in range(5):
        out.append(enc.data("vehicle_attitude", {"timestamp": 2_000 + 100 * k, "q": (1.0, 0.0, 0.25 * k, -0.5),
                                                 "quat_reset_counter": k}))
    out.append(enc.data("every_type", {"timestamp": 2_050, "i8": -128, "u8": 255, "i16": -32768, "u16": 65535,
                                       "i32": -(1 << 31), "u32": (1 << 32) - 1, "i64": -(1 << 63), "f64": 1e300,
                                       "flag": True, "arr": (0.5, -1.5, 3.0), "label": "hover"}))
    out.append(enc.log(LogLevel.WARNING, 2_300, "Failsafe activated"))
    out.append(enc.parameter("COM_OF_LOSS_T", 2.0, False))
    out.append(enc.sync())
    path.write_bytes(b"".join(out))


def test_pyulog_reads_every_topic_field_info_parameter_and_message_back(tmp_path: Path) -> None:
    path = tmp_path / "a.ulg"
    _write(path)
    log = ULog(str(path))
    assert log.start_timestamp == 1_000
    assert log.msg_info_dict["sys_name"] == "PX4" and log.msg_info_dict["ver_hw"] == "ETASMC_SITL"
    assert log.msg_info_dict["ver_sw_release"] == 0x010F00FF and log.msg_info_dict["time_ref_utc"] == 0
    assert log.initial_parameters == {"COM_OF_LOSS_T": 1.5, "COM_OBL_RC_ACT": 5}
    # pyulog dates a change by the newest data sample before it (the last attitude, 2 400 us)
    assert log.changed_parameters == [(2_400, "COM_OF_LOSS_T", 2.0)]
    att = log.get_dataset("vehicle_attitude").data
    np.testing.assert_array_equal(att["timestamp"], 2_000 + 100 * np.arange(5))
    np.testing.assert_array_equal(att["q[2]"], np.float32(0.25) * np.arange(5))
    np.testing.assert_array_equal(att["q[3]"], -0.5)
    np.testing.assert_array_equal(att["quat_reset_counter"], np.arange(5))
    e = log.get_dataset("every_type").data
    assert [e[k][0] for k in ("i8", "u8", "i16", "u16", "i32", "u32", "i64", "f64", "flag")] == \
        [-128, 255, -32768, 65535, -(1 << 31), (1 << 32) - 1, -(1 << 63), 1e300, 1]
    assert [e[f"arr[{i}]"][0] for i in range(3)] == [0.5, -1.5, 3.0]
    assert bytes(e[f"label[{i}]"][0] for i in range(5)).decode() == "hover"
    assert [(m.timestamp, m.log_level_str(), m.message) for m in log.logged_messages] == \
        [(2_300, "WARNING", "Failsafe activated")]
    assert log.last_timestamp == 2_400


def test_pyulogs_own_writer_reencodes_the_same_content(tmp_path: Path) -> None:
    """Cross-check of two implementations: pyulog writes back what it read of ours; both read the same."""
    ours, theirs = tmp_path / "ours.ulg", tmp_path / "theirs.ulg"
    _write(ours)
    ULog(str(ours)).write_ulog(str(theirs))
    a, b = ULog(str(ours)), ULog(str(theirs))
    assert [d.name for d in a.data_list] == [d.name for d in b.data_list]
    for da, db in zip(a.data_list, b.data_list):
        assert da.data.keys() == db.data.keys()
        for k in da.data:
            np.testing.assert_array_equal(da.data[k], db.data[k])
    assert a.initial_parameters == b.initial_parameters and a.msg_info_dict == b.msg_info_dict


def test_ulog_info_tool_runs_on_it(tmp_path: Path) -> None:
    path = tmp_path / "a.ulg"
    _write(path)
    tool = Path(sys.executable).with_name("ulog_info")
    out = subprocess.run([str(tool), str(path)], capture_output=True, text=True, timeout=60, check=True).stdout
    assert "vehicle_attitude" in out and "every_type" in out and "sys_name: PX4" in out


def test_format_text_round_trips_and_the_header_is_px4s() -> None:
    assert Format.parse(ATT.text) == ATT
    assert ATT.text == "vehicle_attitude:uint64_t timestamp;float[4] q;uint8_t quat_reset_counter;"
    assert header(7) == b"ULog\x01\x12\x35\x01" + (7).to_bytes(8, "little")
    assert ATT.size == 8 + 16 + 1


@pytest.mark.parametrize("values, match", [
    ({"timestamp": 1, "q": (1.0, 0.0)}, r"vehicle_attitude\.q: 2 values, expected 4"),
    ({"timestamp": 1, "speed": 3.0}, r"unknown field\(s\) \['speed'\]; accepted timestamp, q, quat_reset_counter"),
    ({"timestamp": 1, "quat_reset_counter": 256}, r"quat_reset_counter: 256; accepted a whole number in 0\.\.255"),
    ({"timestamp": -1}, r"timestamp: -1; accepted a whole number in 0\.\."),
    ({"timestamp": 1.5}, r"timestamp: 1\.5 is not a whole number"),
])
def test_a_value_that_does_not_fit_names_topic_and_field(values: dict, match: str) -> None:
    enc = UlogEncoder([ATT])
    enc.begin(0)
    enc.subscribe("vehicle_attitude")
    with pytest.raises(ConfigError, match=match):
        enc.data("vehicle_attitude", values)


def test_bad_definitions_are_refused() -> None:
    with pytest.raises(ConfigError, match="first field must be 'uint64_t timestamp'"):
        Format("t", (Field("float", "x"),))
    with pytest.raises(ConfigError, match="type 'float32'; accepted int8_t"):
        Field("float32", "x")
    enc = UlogEncoder([ATT])
    with pytest.raises(ConfigError, match="no format for topic 'battery_status'; defined: vehicle_attitude"):
        enc.subscribe("battery_status")
    with pytest.raises(ConfigError, match="written before subscribe"):
        enc.data("vehicle_attitude", {"timestamp": 0})


def test_the_fast_path_packs_what_the_checked_path_packs() -> None:
    """`Format.pack` (one generated struct call) against `pack_checked` (every value checked first) on every topic
    the vehicles log, every field given (ints, whole floats for int fields, NaN, bools) and none given; `writer`
    against `data`."""
    from etasmc_sitl.shim.log_topics import TOPICS

    def value(f: Field, k: int):
        if f.type == "bool":
            return k % 2 == 0
        if f.type in ("float", "double"):
            return float("nan") if k % 3 == 0 else 0.25 * k - 1.0
        return float(k % 100) if k % 2 else k % 100          # a whole float in an int field: the checked path
    enc = UlogEncoder(TOPICS)
    enc.begin(0)
    for fmt in TOPICS:
        values = {f.name: tuple(value(f, i + j) for j in range(f.length)) if f.length else value(f, i)
                  for i, f in enumerate(fmt.fields)}
        for v in (values, {}, {"timestamp": 7}):
            assert fmt.pack(v) == fmt.pack_checked(v), fmt.name
        enc.subscribe(fmt.name)
        assert enc.writer(fmt.name)(values) == enc.data(fmt.name, values)
