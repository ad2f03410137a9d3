"""``.npz`` trajectory files: members read in place (stored) or via a temporary file."""

from __future__ import annotations

import struct
import tempfile
import zipfile
from typing import IO, Any

import numpy as np

from ._arrays import DERIV_NAMES, FileArray, InputError, ProfileInput, check_array, check_dt, fail

__all__ = ["load_npz"]

_NPY_MAGIC = b"\x93NUMPY"


def _read_npy_header(fp: IO[bytes]) -> tuple[tuple[int, ...], bool, np.dtype[Any]]:
    fmt = np.lib.format
    version = fmt.read_magic(fp)
    if version == (1, 0):
        return fmt.read_array_header_1_0(fp)  # type: ignore[no-any-return]
    if version == (2, 0):
        return fmt.read_array_header_2_0(fp)  # type: ignore[no-any-return]
    return fmt._read_array_header(fp, version)  # type: ignore[attr-defined,no-any-return]


def _member_data_offset(fh: IO[bytes], info: zipfile.ZipInfo) -> int:
    """Byte offset in the archive of a stored member's first byte (after its local header)."""
    fh.seek(info.header_offset)
    local = fh.read(30)
    if len(local) != 30 or local[:4] != b"PK\x03\x04":
        raise ValueError("bad local file header")
    name_len, extra_len = struct.unpack("<HH", local[26:30])
    return info.header_offset + 30 + name_len + extra_len


def _npz_member(
    path: str, zf: zipfile.ZipFile, fh: IO[bytes], name: str, temps: list[IO[bytes]]
) -> Any:
    """One member as a :class:`FileArray` (stored: read in place; compressed: copied to an
    anonymous temporary file, appended to ``temps``), or a plain array for small members
    (``dt``) and Fortran-ordered ones (those are loaded whole)."""
    info = zf.getinfo(name + ".npy")
    with zf.open(info) as member:
        shape, fortran, dtype = _read_npy_header(member)
        header_len = member.tell()
        if dtype.hasobject:
            raise fail(path, f"array {name!r} holds Python objects; save numeric arrays")
        if len(shape) != 3 or fortran or info.file_size < (1 << 16):
            member.seek(0)
            return np.lib.format.read_array(member, allow_pickle=False)
        size = int(np.prod(shape)) * dtype.itemsize
        if info.file_size < header_len + size:
            raise fail(path, f"array {name!r} is truncated")
        if info.compress_type == zipfile.ZIP_STORED:
            offset = _member_data_offset(fh, info) + header_len
            return FileArray(fh, offset, dtype, shape)  # type: ignore[arg-type]
        tmp = tempfile.TemporaryFile()
        temps.append(tmp)
        while chunk := member.read(1 << 22):
            tmp.write(chunk)
        tmp.flush()
    return FileArray(tmp, 0, dtype, shape)  # type: ignore[arg-type]


def load_npz(path: str) -> ProfileInput:
    try:
        fh = open(path, "rb")
    except FileNotFoundError:
        raise fail(path, "no such file") from None
    except OSError as exc:
        raise fail(path, f"cannot open ({exc.strerror or exc})") from None
    magic = fh.read(6)
    if magic == _NPY_MAGIC:
        fh.close()
        raise fail(
            path,
            "is a .npy file (one array), not an .npz archive; save the arrays with "
            "numpy.savez(path, q=q, dt=dt) (or q, qd, qdd, qddd, qdddd)",
        )
    temps: list[IO[bytes]] = []
    try:
        zf = zipfile.ZipFile(fh)
        names = [n[:-4] for n in zf.namelist() if n.endswith(".npy")]
        arrays = {k: _npz_member(path, zf, fh, k, temps) for k in names}
    except BaseException as exc:
        for f in [fh, *temps]:
            f.close()
        if isinstance(exc, (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError)) and (
            not isinstance(exc, InputError)
        ):
            msg = f"not a readable .npz file ({exc.__class__.__name__}: {exc})"
            raise fail(path, msg) from None
        raise
    if "q" not in arrays:
        raise fail(path, f"no array 'q' (N, T, n); arrays in the file: {sorted(arrays)}")
    q = check_array(path, "q", arrays["q"], None)
    present = [k for k in DERIV_NAMES if k in arrays]
    dt = check_dt(path, arrays["dt"]) if "dt" in arrays else None
    derivs = None
    if present:
        missing = [k for k in DERIV_NAMES if k not in arrays]
        if missing:
            raise fail(
                path,
                f"has {', '.join(present)} but not {', '.join(missing)}: give all four "
                "derivative arrays qd, qdd, qddd, qdddd, or only 'q' and 'dt'",
            )
        derivs = [check_array(path, k, arrays[k], tuple(q.shape)) for k in DERIV_NAMES]
    elif dt is None:
        raise fail(
            path,
            "needs either 'dt' (a scalar: uniform samples, fitted by a spline) or the "
            f"derivative arrays qd, qdd, qddd, qdddd; arrays in the file: {sorted(arrays)}",
        )
    return ProfileInput(path, q, derivs, dt, None)
