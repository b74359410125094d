"""What the vehicle's MAVLink FTP serves: its files, as PX4 SITL's root shows them (the hardware's
/fs/microsd an alias of it), with no protocol in it:

    /log/YYYY-MM-DD/HH_MM_SS.ulg    the flight logs (`etasmc_sitl.shim.flight_log`), read and write: PX4's
                                    logs directory; files and directories may be created, written, renamed,
                                    truncated and removed there (not the log being written)
    /etc/extras/component_general.json   the general component metadata COMPONENT_METADATA points to
    @PARAM/param.pck[?start=&count=&withdefaults=]  every parameter in PX4's packed format (read only,
                                    made at the moment it is opened, as PX4's ParamPckFile,
                                    src/modules/mavlink/mavlink_ftp_param.cpp)

A directory is listed PX4's way (entries "F<name>\\t<size>", "D<name>", "S" to skip, NUL-terminated, from
the offset-th entry; NAK EOF past the last). A path that would leave the log directory (".." or a link out
of it) is refused (NAK FAIL), never followed. Whatever cannot be served raises `Refused` with the error
PX4 answers; the sessions and the opcodes are `etasmc_sitl.shim.ftp`'s.
"""

from __future__ import annotations

import errno
import io
import json
import os
import struct
import zlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO

from etasmc_sitl.shim.context import ShimContext
from etasmc_sitl.shim.ftp_payload import MAX_DATA, FtpError, Refused

GENERAL_METADATA_PATH = "etc/extras/component_general.json"
GENERAL_METADATA = json.dumps({"version": 1, "metadataTypes": []}, separators=(",", ":")).encode()
GENERAL_METADATA_CRC = zlib.crc32(GENERAL_METADATA) & 0xFFFFFFFF
GENERAL_METADATA_URI = "mftp://" + GENERAL_METADATA_PATH
PARAM_PCK = "@PARAM/param.pck"
PCK_MAGIC, PCK_MAGIC_DEFAULTS = 0x671B, 0x671C
PCK_INT32, PCK_FLOAT = 3, 4


# ================================================================== @PARAM/param.pck
def param_pck(entries: Sequence[tuple[str, bool, float, float]], *, with_defaults: bool, total: int,
              block_size: int = MAX_DATA) -> bytes:
    """PX4's packed parameter file (ArduPilot's AP_Filesystem_Param format, as mavlink_ftp_param.h documents
    it): header u16 magic (0x671B, 0x671C with defaults), u16 entries, u16 total; then per parameter (name
    order) u8 type (3 int32, 4 float) | 0x10 when a default follows, u8 common prefix length | (suffix
    length - 1) << 4, the name's suffix, the value (4 bytes) and, with defaults, the default when it
    differs; zero padding keeps a value and its default inside one `block_size` read. `entries`:
    (name, is_int32, value, default)."""
    out = bytearray(struct.pack("<HHH", PCK_MAGIC_DEFAULTS if with_defaults else PCK_MAGIC, len(entries), total))
    prev = ""
    for name, is_int, value, default in entries:
        raw = name.encode("ascii")
        common = 0
        while common < len(raw) and common < len(prev) and raw[common] == ord(prev[common]) and common < 15:
            common += 1
        if common == len(raw):           # the format cannot say an empty suffix
            common -= 1
        suffix = raw[common:]
        pack = (lambda v: struct.pack("<i", int(v))) if is_int else (lambda v: struct.pack("<f", v))
        value_b, default_b = pack(value), pack(default)
        add_default = with_defaults and value_b != default_b
        data = value_b + (default_b if add_default else b"")
        entry = bytes([(PCK_INT32 if is_int else PCK_FLOAT) | (0x10 if add_default else 0),
                       common | ((len(suffix) - 1) << 4)]) + suffix + data
        end_mod = (len(out) + len(entry)) % block_size
        if 0 < end_mod < len(data):
            out += b"\0" * (len(data) - end_mod)
        out += entry
        prev = name
    return bytes(out)


def param_pck_for(shim: ShimContext, query: str) -> bytes:
    """@PARAM/param.pck for this vehicle's parameters now; `query` as PX4 parses it (start, count,
    withdefaults); a bad one is Refused(FAIL)."""
    from etasmc_sitl.plant.params import ParamType

    opts = {"start": 0, "count": 0, "withdefaults": 0}
    for part in filter(None, query.split("&")):
        key, _, value = part.partition("=")
        if key in opts:
            try:
                opts[key] = int(value)
            except ValueError:
                raise Refused(FtpError.FAIL) from None
    table = shim.params
    names = sorted(table.names)
    start, count = opts["start"], opts["count"]
    if not (0 <= start < len(names)) or not (0 <= count < 65535) or opts["withdefaults"] not in (0, 1):
        raise Refused(FtpError.FAIL)
    chosen = names[start:start + count] if count else names[start:]
    entries = [(n, table.spec(n).type is ParamType.INT32, table.get(n), table.spec(n).default) for n in chosen]
    return param_pck(entries, with_defaults=opts["withdefaults"] == 1, total=len(names))


# ================================================================== paths
def split(path: str) -> list[str]:
    p = path.strip().lstrip("/")
    if p.startswith("fs/microsd"):
        p = p[len("fs/microsd"):].lstrip("/")
    parts = [s for s in p.split("/") if s not in ("", ".")]
    if ".." in parts:
        raise Refused(FtpError.FAIL)
    return parts


def real(shim: ShimContext, parts: list[str]) -> Path:
    """The real path under the log directory that `parts` (starting with "log") names."""
    log = shim.flight_log
    if log is None or not parts or parts[0] != "log":
        raise Refused(FtpError.FILE_NOT_FOUND)
    root = Path(log.directory)
    p = root.joinpath(*parts[1:])
    try:
        resolved, base = p.resolve(), root.resolve()
    except OSError:
        raise Refused(FtpError.FAIL) from None
    if resolved != base and base not in resolved.parents:
        raise Refused(FtpError.FAIL)
    return p


def virtual(shim: ShimContext, path: str) -> bytes | None:
    if path.startswith(PARAM_PCK) and path[len(PARAM_PCK):len(PARAM_PCK) + 1] in ("", "?"):
        return param_pck_for(shim, path[len(PARAM_PCK) + 1:])
    if "/".join(split(path)) == GENERAL_METADATA_PATH:
        return GENERAL_METADATA
    return None


def writable(shim: ShimContext, path: str) -> Path:
    p = real(shim, split(path))
    log = shim.flight_log
    current = log.current if log is not None else None
    if p == Path(log.directory) or (current is not None and p.resolve() == Path(current).resolve()):
        raise Refused(FtpError.FILE_PROTECTED)
    return p


def os_call(action: Callable[[], object]) -> None:
    """Do one file-system change; its OSError as PX4 answers it."""
    try:
        action()
    except FileExistsError:
        raise Refused(FtpError.FILE_EXISTS) from None
    except FileNotFoundError:
        raise Refused(FtpError.FILE_NOT_FOUND) from None
    except OSError as exc:
        raise Refused(FtpError.FAIL_ERRNO, exc.errno or errno.EIO) from None


# ================================================================== what the opcodes read
def list_directory(shim: ShimContext, path: str, offset: int) -> bytes:
    """LIST_DIRECTORY's data: the entries from the `offset`-th that fit in one reply."""
    parts = split(path)
    if not parts:
        entries = ["Detc"] + (["Dlog"] if shim.flight_log is not None else [])
    elif parts == ["etc"]:
        entries = ["Dextras"]
    elif parts == ["etc", "extras"]:
        entries = [f"Fcomponent_general.json\t{len(GENERAL_METADATA)}"]
    else:
        entries = _list_real(real(shim, parts), empty_if_missing=parts == ["log"])
    if offset >= len(entries):
        if offset == 0:
            return b""
        raise Refused(FtpError.EOF)
    out = bytearray()
    for e in entries[offset:]:
        raw = e.encode("utf-8", "replace")[:MAX_DATA - 2] + b"\0"
        if len(out) + len(raw) > MAX_DATA:
            break
        out += raw
    return bytes(out)


def _list_real(d: Path, *, empty_if_missing: bool) -> list[str]:
    """A real directory's entries, PX4's way (files with their size, links and others skipped)."""
    if empty_if_missing and not d.exists():
        return []                         # no flight logged yet: PX4's log directory, empty
    if not d.is_dir():
        raise Refused(FtpError.FILE_NOT_FOUND)
    entries = []
    try:
        for child in sorted(d.iterdir()):
            if child.is_symlink():
                entries.append("S")
            elif child.is_dir():
                entries.append("D" + child.name)
            elif child.is_file():
                entries.append(f"F{child.name}\t{child.stat().st_size}")
            else:
                entries.append("S")
    except OSError as exc:
        raise Refused(FtpError.FAIL_ERRNO, exc.errno or errno.EIO) from None
    return entries


def open_read(shim: ShimContext, path: str) -> tuple[IO[bytes], int, Path | None]:
    """OPEN_FILE_RO: (the open file, its size, the real path; None for a virtual file)."""
    data = virtual(shim, path)
    if data is not None:
        return io.BytesIO(data), len(data), None
    p = real(shim, split(path))
    if not p.is_file():
        raise Refused(FtpError.FILE_NOT_FOUND)
    try:
        fh = open(p, "rb")
        size = os.fstat(fh.fileno()).st_size
    except OSError as exc:
        raise Refused(FtpError.FAIL_ERRNO, exc.errno or errno.EIO) from None
    return fh, size, p


def open_write(shim: ShimContext, path: str, *, create: bool) -> tuple[IO[bytes], int, Path]:
    """OPEN_FILE_WO (`create` False: an existing file kept) or CREATE_FILE (truncated): (file, size, path)."""
    p = writable(shim, path)
    if p.is_dir():
        raise Refused(FtpError.FAIL_ERRNO, errno.EISDIR)
    try:
        fh = open(p, "w+b" if create else ("r+b" if p.exists() else "w+b"))
        size = os.fstat(fh.fileno()).st_size
    except OSError as exc:
        raise Refused(FtpError.FAIL_ERRNO, exc.errno or errno.EIO) from None
    return fh, size, p


def crc32(shim: ShimContext, path: str) -> int:
    """CALC_FILE_CRC32: the whole file's CRC-32."""
    data = virtual(shim, path)
    if data is None:
        p = real(shim, split(path))
        if not p.is_file():
            raise Refused(FtpError.FILE_NOT_FOUND)
        crc = 0
        with open(p, "rb") as fh:
            while chunk := fh.read(65536):
                crc = zlib.crc32(chunk, crc)
    else:
        crc = zlib.crc32(data)
    return crc & 0xFFFFFFFF
