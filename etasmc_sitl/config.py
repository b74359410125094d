"""One loader for every TOML file of the project: scenario, mission, study, wind.

Files are read into frozen dataclasses that validate themselves in `__post_init__`. `build()` turns a
mapping into such a dataclass, recursing into nested dataclass fields, and rejects unknown keys with
a message that names the key, where it was found and the keys accepted (in the spirit of
python-control's `unknown parameter` check). `to_toml()` writes a resolved configuration back.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from fractions import Fraction
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import tomli_w

from etasmc_sitl.errors import ConfigError

T = TypeVar("T")


def read_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a missing or malformed file is a ConfigError naming the file."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{p}: a folder; expected a TOML file") from None
    except PermissionError:
        raise ConfigError(f"{p}: not readable (permission denied)") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not a text file (byte {exc.start} is not UTF-8); expected a TOML file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None


def build(cls: type[T], mapping: Any, where: str, section: str = "") -> T:
    """Build dataclass `cls` from `mapping`, rejecting unknown keys. Errors read
    "<where> [<section>]: <what was wrong>", `where` naming the file, `section` the TOML table."""
    where_full = f"{where} [{section}]" if section else where
    if not isinstance(mapping, dict):
        raise ConfigError(f"{where_full}: expected a table, got {type(mapping).__name__} {mapping!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(mapping) - set(fields))
    if unknown:
        raise ConfigError(
            f"{where_full}: unknown key{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}; "
            f"accepted: {', '.join(sorted(fields))}"
        )
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for name, value in mapping.items():
        target = _dataclass_in(hints.get(name))
        if target is not None:
            value = build(target, value, where, f"{section}.{name}" if section else name)
        kwargs[name] = value
    missing = [
        n for n, f in fields.items()
        if n not in kwargs and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]
    if missing:
        raise ConfigError(f"{where_full}: missing required key{'s' if len(missing) > 1 else ''} {', '.join(map(repr, missing))}")
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        msg = str(exc)
        raise type(exc)(msg if msg.startswith(where) else f"{where_full}: {msg}") from None


def _dataclass_in(hint: Any) -> type | None:
    if dataclasses.is_dataclass(hint):
        return hint
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        for arg in typing.get_args(hint):
            if dataclasses.is_dataclass(arg):
                return arg
    return None


def to_plain(obj: Any) -> Any:
    """A dataclass (possibly nested, with numpy arrays) as plain TOML-writable Python values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out = {}
        for f in dataclasses.fields(obj):
            if not f.init:
                continue
            v = to_plain(getattr(obj, f.name))
            if v is not None:
                out[f.name] = v
        return out
    if isinstance(obj, np.ndarray):
        return to_plain(obj.tolist())
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_plain(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, Fraction):
        return f"{obj.numerator}/{obj.denominator}"
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if hasattr(obj, "value") and hasattr(type(obj), "__members__"):  # Enum
        return obj.value
    return obj


def to_toml(obj: Any, header: str = "") -> str:
    return dump_toml(to_plain(obj), header)


def dump_toml(data: dict[str, Any], header: str = "") -> str:
    """Plain data as TOML text, with `header` as comment lines on top."""
    text = tomli_w.dumps(data)
    if header:
        text = "".join(f"# {line}\n" for line in header.splitlines()) + "\n" + text
    return text
