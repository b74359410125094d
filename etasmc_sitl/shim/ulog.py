"""A ULog encoder: PX4's log file format as bytes, no files, no sockets, no clock.

The format is PX4's (https://docs.px4.io/main/en/dev_log/ulog_file_format.html), version 1, little-endian:

    header       b"ULog" 0x01 0x12 0x35, version u8 (1), timestamp u64 (microseconds since boot)
    then messages, each `msg_size u16, msg_type u8` and `msg_size` bytes:
    'B' flag bits        compat_flags u8[8], incompat_flags u8[8], appended_offsets u64[3] (first message)
    'F' format           "name:type field;type field;..." (types below, arrays as `float[4] q`)
    'I' info             key_len u8, "type key", value (e.g. "char[3] sys_name" "PX4")
    'P' parameter        as info, type int32_t or float only (in the definitions: the initial values;
                         in the data section: a change)
    'A' add logged       multi_id u8, msg_id u16, message name (subscribes a format under a msg_id)
    'D' data             msg_id u16, the fields packed in format order (no padding: none is declared)
    'L' logging          log_level u8 (ASCII '0'..'7', as syslog), timestamp u64, text
    'S' sync             the 8 magic bytes, so that a reader can resynchronise after corruption

`Format` is one topic's definition (PX4's msg/*.msg names and types, chosen by the caller); `UlogEncoder`
hands out the bytes of a whole file in order: `begin(...)` (header, flags, info, formats, parameters),
then `subscribe`, `data`, `log`, `parameter`, `sync` in any order. A value that does not fit its field
(wrong array length, unknown field, out of an integer's range) is a ConfigError naming topic and field.
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field

from etasmc_sitl.errors import ConfigError

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
SYNC_MAGIC = bytes((0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12))
MAX_MESSAGE_BYTES = 0xFFFF

# ULog type name -> struct code (little-endian, no alignment)
TYPES: dict[str, str] = {
    "int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i", "uint32_t": "I",
    "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d", "bool": "?", "char": "c",
}
_INT_RANGE = {code: (-(1 << (8 * n - 1)), (1 << (8 * n - 1)) - 1) if code.islower() else (0, (1 << (8 * n)) - 1)
              for code, n in (("b", 1), ("B", 1), ("h", 2), ("H", 2), ("i", 4), ("I", 4), ("q", 8), ("Q", 8))}


class LogLevel(enum.IntEnum):
    """'L' message levels (syslog's, as PX4's logger writes them: the ASCII digit)."""

    EMERG = 0
    ALERT = 1
    CRIT = 2
    ERR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


@dataclass(frozen=True, slots=True)
class Field:
    """One field of a topic: ULog type, name, array length (0 = a scalar)."""

    type: str
    name: str
    length: int = 0

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise ConfigError(f"ULog field {self.name!r}: type {self.type!r}; accepted {', '.join(TYPES)}")
        if not self.name.isidentifier():
            raise ConfigError(f"ULog field name {self.name!r}: expected an identifier")
        if not (isinstance(self.length, int) and 0 <= self.length <= 4096):
            raise ConfigError(f"ULog field {self.name!r}: array length {self.length!r}; accepted 0 (scalar)..4096")

    @property
    def declaration(self) -> str:
        return f"{self.type}[{self.length}] {self.name}" if self.length else f"{self.type} {self.name}"


@dataclass(frozen=True, slots=True)
class Format:
    """One topic's format: its name and fields; the first field must be `uint64_t timestamp` (as in
    every PX4 message: microseconds since boot)."""

    name: str
    fields: tuple[Field, ...]
    _struct: struct.Struct = field(init=False, repr=False, compare=False)
    _index: dict[str, Field] = field(init=False, repr=False, compare=False)
    _fast: object = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise ConfigError(f"ULog topic name {self.name!r}: expected an identifier")
        if not self.fields or self.fields[0] != Field("uint64_t", "timestamp"):
            raise ConfigError(f"ULog topic {self.name!r}: the first field must be 'uint64_t timestamp'")
        names = [f.name for f in self.fields]
        if len(set(names)) != len(names):
            raise ConfigError(f"ULog topic {self.name!r}: a field name twice in {names}")
        code = "<" + "".join((f"{f.length}s" if f.type == "char" else f"{f.length}{TYPES[f.type]}")
                             if f.length else TYPES[f.type] for f in self.fields)
        object.__setattr__(self, "_struct", struct.Struct(code))
        object.__setattr__(self, "_index", {f.name: f for f in self.fields})
        object.__setattr__(self, "_fast", None if any(f.type == "char" for f in self.fields) else _fast_packer(self))

    @classmethod
    def parse(cls, text: str) -> "Format":
        """`name:type field;type[n] field;...` (the 'F' message's own text) -> Format."""
        name, sep, body = text.partition(":")
        if not sep:
            raise ConfigError(f"ULog format {text!r}: expected 'name:type field;...'")
        fields = []
        for decl in filter(None, (d.strip() for d in body.split(";"))):
            type_, _, fname = decl.partition(" ")
            length = 0
            if type_.endswith("]") and "[" in type_:
                type_, _, n = type_[:-1].partition("[")
                length = int(n)
            fields.append(Field(type_, fname.strip(), length))
        return cls(name.strip(), tuple(fields))

    @property
    def text(self) -> str:
        return f"{self.name}:" + "".join(f"{f.declaration};" for f in self.fields)

    @property
    def size(self) -> int:
        """Bytes of one 'D' payload after its msg_id."""
        return self._struct.size

    @property
    def field_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.fields)

    def pack(self, values: Mapping[str, object]) -> bytes:
        """The fields of one sample, in format order; a field not given is zero (an empty string, all
        zeros for an array). A value that does not fit is a ConfigError naming the field (`pack_checked`);
        values that fit take a fast path (struct's own checks), as the logger packs thousands a second."""
        fast = self._fast
        if fast is not None and self._index.keys() >= values.keys():
            try:
                return fast(values.get)                                   # type: ignore[operator]
            except (struct.error, TypeError):
                pass                          # a value that does not fit: the checked path says which
        return self.pack_checked(values)

    def pack_checked(self, values: Mapping[str, object]) -> bytes:
        """`pack`, every value checked against its field first (a ConfigError names the field)."""
        unknown = set(values) - set(self._index)
        if unknown:
            raise ConfigError(f"ULog topic {self.name!r}: unknown field(s) {sorted(unknown)}; "
                              f"accepted {', '.join(self.field_names)}")
        flat: list[object] = []
        for f in self.fields:
            v = values.get(f.name)
            code = TYPES[f.type]
            if f.type == "char":
                raw = b"" if v is None else (v.encode() if isinstance(v, str) else bytes(v))
                if f.length:
                    if len(raw) > f.length:
                        raise ConfigError(f"ULog {self.name}.{f.name}: {len(raw)} characters, at most {f.length}")
                    flat.append(raw)
                else:
                    flat.append(raw[:1] or b"\0")
                continue
            if f.length:
                seq = [0] * f.length if v is None else list(v)            # type: ignore[arg-type]
                if len(seq) != f.length:
                    raise ConfigError(f"ULog {self.name}.{f.name}: {len(seq)} values, expected {f.length}")
                flat.extend(_check(self.name, f, code, x) for x in seq)
            else:
                flat.append(_check(self.name, f, code, 0 if v is None else v))
        return self._struct.pack(*flat)


def _fast_packer(fmt: Format):
    """`get -> bytes` for a format without char fields: one struct.pack call with every field in order, a missing
    one zero (an array: zeros); struct raises for a value that does not fit (a wrong array length included).
    Generated once per format, as dataclasses and namedtuple generate theirs: the logger packs thousands of
    samples a second and a loop over the fields per sample would cost it more than all the rest."""
    args = []
    for i, f in enumerate(fmt.fields):
        args.append(f"*_get({f.name!r}, _z{f.length})" if f.length else f"_get({f.name!r}, 0)")
    zeros = {f"_z{f.length}": (0,) * f.length for f in fmt.fields if f.length}
    src = f"lambda _get: _pack({', '.join(args)})"
    return eval(src, {"_pack": fmt._struct.pack, **zeros})              # noqa: S307 - our own field names only


def _check(topic: str, f: Field, code: str, v: object) -> object:
    if code == "?":
        return bool(v)
    if code in "fd":
        return float(v)                                                    # type: ignore[arg-type]
    if isinstance(v, float):
        if not (math.isfinite(v) and v == int(v)):
            raise ConfigError(f"ULog {topic}.{f.name}: {v!r} is not a whole number ({f.type})")
        v = int(v)
    lo, hi = _INT_RANGE[code]
    if not (isinstance(v, int) and lo <= v <= hi):
        raise ConfigError(f"ULog {topic}.{f.name}: {v!r}; accepted a whole number in {lo}..{hi} ({f.type})")
    return v


def _message(msg_type: bytes, payload: bytes) -> bytes:
    if len(payload) > MAX_MESSAGE_BYTES:
        raise ConfigError(f"ULog message {msg_type!r}: {len(payload)} bytes, at most {MAX_MESSAGE_BYTES}")
    return struct.pack("<HB", len(payload), msg_type[0]) + payload


def header(timestamp_us: int) -> bytes:
    """The 16-byte file header; `timestamp_us` is the logger's start, microseconds since boot."""
    return MAGIC + bytes([VERSION]) + struct.pack("<Q", int(timestamp_us))


def flag_bits(compat: Sequence[int] = (0,) * 8, incompat: Sequence[int] = (0,) * 8) -> bytes:
    """'B': no flags (no default parameters, no appended data)."""
    return _message(b"B", bytes(compat) + bytes(incompat) + struct.pack("<3Q", 0, 0, 0))


def format_message(fmt: Format) -> bytes:
    return _message(b"F", fmt.text.encode())


def _typed_value(key: str, value: object, type_: str | None) -> tuple[str, bytes]:
    if type_ is None:
        if isinstance(value, str):
            type_ = "char"
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"ULog info/parameter {key!r}: value {value!r}; accepted str, int or float")
        else:
            type_ = "int32_t" if isinstance(value, int) else "float"
    if type_ == "char":
        raw = str(value).encode()
        return f"char[{len(raw)}] {key}", raw
    if type_ not in TYPES:
        raise ConfigError(f"ULog info/parameter {key!r}: type {type_!r}; accepted {', '.join(TYPES)}")
    f = Field(type_, key)
    return f"{type_} {key}", struct.pack("<" + TYPES[type_], _check("info", f, TYPES[type_], value))


def info(key: str, value: str | int | float, type_: str | None = None) -> bytes:
    """'I': a str is char[n], an int int32_t, a float float, unless `type_` says otherwise."""
    decl, raw = _typed_value(key, value, type_)
    k = decl.encode()
    if len(k) > 255:
        raise ConfigError(f"ULog info key {key!r}: longer than 255 bytes with its type")
    return _message(b"I", bytes([len(k)]) + k + raw)


def parameter(name: str, value: int | float, *, integer: bool) -> bytes:
    """'P': an INT32 parameter as int32_t, a REAL32 one as float (ULog's only parameter types)."""
    decl, raw = _typed_value(name, int(value) if integer else float(value), "int32_t" if integer else "float")
    k = decl.encode()
    return _message(b"P", bytes([len(k)]) + k + raw)


def add_logged(msg_id: int, multi_id: int, name: str) -> bytes:
    return _message(b"A", struct.pack("<BH", multi_id, msg_id) + name.encode())


def data(msg_id: int, packed: bytes) -> bytes:
    return _message(b"D", struct.pack("<H", msg_id) + packed)


def logging(level: LogLevel, timestamp_us: int, text: str) -> bytes:
    return _message(b"L", bytes([ord(str(int(level)))]) + struct.pack("<Q", int(timestamp_us)) + text.encode())


def sync() -> bytes:
    return _message(b"S", SYNC_MAGIC)


class UlogEncoder:
    """The bytes of one ULog file, in order. `begin` writes the definitions section; every later call
    returns bytes of the data section. Holds only which formats exist and which topics are subscribed."""

    def __init__(self, formats: Iterable[Format]) -> None:
        self.formats: dict[str, Format] = {}
        for fmt in formats:
            if fmt.name in self.formats:
                raise ConfigError(f"ULog topic {fmt.name!r} defined twice")
            self.formats[fmt.name] = fmt
        self._msg_ids: dict[tuple[str, int], int] = {}
        self._begun = False

    def begin(self, timestamp_us: int, infos: Mapping[str, str | int | float | tuple[object, str]] = {},
              parameters: Iterable[tuple[str, float, bool]] = ()) -> bytes:
        """Header, flag bits, info (a value or (value, ULog type)), every format, then the initial
        parameters as (name, value, is_integer)."""
        if self._begun:
            raise ConfigError("ULog: begin() twice on one encoder")
        self._begun = True
        out = [header(timestamp_us), flag_bits()]
        for key, value in infos.items():
            out.append(info(key, *value) if isinstance(value, tuple) else info(key, value))
        out += [format_message(f) for f in self.formats.values()]
        out += [parameter(name, value, integer=integer) for name, value, integer in parameters]
        return b"".join(out)

    def subscribe(self, topic: str, multi_id: int = 0) -> bytes:
        """'A' for a defined topic (instance `multi_id`); its msg_id is the next free one."""
        if topic not in self.formats:
            raise ConfigError(f"ULog: no format for topic {topic!r}; defined: {', '.join(self.formats)}")
        key = (topic, multi_id)
        if key in self._msg_ids:
            raise ConfigError(f"ULog: topic {topic!r} instance {multi_id} subscribed twice")
        msg_id = self._msg_ids[key] = len(self._msg_ids)
        return add_logged(msg_id, multi_id, topic)

    def subscribed(self, topic: str, multi_id: int = 0) -> bool:
        return (topic, multi_id) in self._msg_ids

    def data(self, topic: str, values: Mapping[str, object], multi_id: int = 0) -> bytes:
        """'D' for one sample of a subscribed topic."""
        try:
            msg_id = self._msg_ids[(topic, multi_id)]
        except KeyError:
            raise ConfigError(f"ULog: topic {topic!r} instance {multi_id} written before subscribe()") from None
        return data(msg_id, self.formats[topic].pack(values))

    def writer(self, topic: str, multi_id: int = 0) -> Callable[[Mapping[str, object]], bytes]:
        """`data` for one subscribed topic instance as a function of the values: its message header made once
        (a format's payload has a fixed size), for a caller that writes the topic thousands of times."""
        try:
            msg_id = self._msg_ids[(topic, multi_id)]
        except KeyError:
            raise ConfigError(f"ULog: topic {topic!r} instance {multi_id} written before subscribe()") from None
        fmt = self.formats[topic]
        size = fmt.size + 2
        if size > MAX_MESSAGE_BYTES:
            raise ConfigError(f"ULog message b'D': {size} bytes, at most {MAX_MESSAGE_BYTES}")
        prefix = struct.pack("<HBH", size, ord("D"), msg_id)
        pack = fmt.pack
        return lambda values: prefix + pack(values)

    @staticmethod
    def log(level: LogLevel, timestamp_us: int, text: str) -> bytes:
        return logging(level, timestamp_us, text)

    @staticmethod
    def parameter(name: str, value: float, integer: bool) -> bytes:
        return parameter(name, value, integer=integer)

    @staticmethod
    def sync() -> bytes:
        return sync()
