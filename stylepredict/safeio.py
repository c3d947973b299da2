"""One door for every output file: never over an input, never half-written, one-line errors.

Every writer of the package goes through :func:`atomic_output` (or the :func:`write_parquet` /
:func:`write_text` shortcuts built on it):

- the output is refused if it resolves (symlinks followed, hard links compared by inode) to
  any of the inputs, or if it is an existing folder;
- the bytes go to a temporary file in the target folder, which is renamed into place only
  after the writer returned without error and the data reached the disk (``fsync``), so a full
  disk, a kill or a crash never leaves a partial file under the output name;
- operating-system errors (unwritable folder, full disk, name too long, parent is a file)
  become an :class:`OutputError`: one line naming the path and the reason.
"""

from __future__ import annotations

import contextlib
import errno
import io
import os
import secrets
import stat
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

from stylepredict.errors import StylePredictError

if TYPE_CHECKING:
    import polars as pl

__all__ = [
    "InputError",
    "OutputError",
    "atomic_output",
    "check_output",
    "check_outputs",
    "describe_os_error",
    "require_regular_file",
    "write_parquet",
    "write_text",
]

#: Longest stem of the original name kept in a temporary name [characters]; the rest of the
#: temporary name (dot, random token, suffix) adds 22 characters, well under NAME_MAX (255).
_TMP_STEM_CHARS = 64
TMP_SUFFIX = ".partial"


class OutputError(StylePredictError):
    """An output cannot be written: it is an input, a folder, or the OS refused the write."""


class InputError(StylePredictError):
    """An input is not a regular file (a FIFO, device or socket would block or mislead)."""


_KINDS = (
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISDIR, "a folder"),
)


def require_regular_file(path: PathLike) -> None:
    """Refuse anything but a regular file (symlinks followed), without opening it.

    Raises:
        InputError: the path is a FIFO, device, socket or folder, or cannot be examined.
    """
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {describe_os_error(exc)}") from None
    if stat.S_ISREG(mode):
        return
    kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
    raise InputError(f"{path}: is {kind}, not a regular file; refusing to read it")


PathLike = str | os.PathLike[str]


def describe_os_error(exc: OSError) -> str:
    """The reason of an OS error in words (``strerror``), without the repeated path."""
    if exc.errno is not None and exc.strerror:
        return f"{exc.strerror} ({errno.errorcode.get(exc.errno, exc.errno)})"
    return " ".join(str(exc).split())


def _same(a: Path, b: Path) -> bool:
    try:
        if a.resolve() == b.resolve():
            return True
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_output(output: PathLike, inputs: Iterable[PathLike] = ()) -> Path:
    """Refuse an output that is one of the inputs or a folder; return it resolved.

    Args:
        output: the path to be written.
        inputs: the paths the command reads (files or folders).

    Returns:
        The output path with symlinks resolved (the file that will be replaced).

    Raises:
        OutputError: the output resolves to an input, or is an existing folder.
    """
    out = Path(output)
    for src in inputs:
        src_path = Path(src)
        if _same(out, src_path):
            raise OutputError(
                f"{out}: refusing to overwrite the input {src_path} with the output "
                "(choose another output path)"
            )
    try:
        resolved = out.resolve()
    except OSError as exc:
        raise OutputError(f"{out}: cannot resolve: {describe_os_error(exc)}") from None
    try:
        is_dir = stat.S_ISDIR(os.stat(resolved).st_mode)
    except FileNotFoundError:
        is_dir = False
    except OSError as exc:
        raise OutputError(f"{out}: cannot write: {describe_os_error(exc)}") from None
    if is_dir:
        raise OutputError(f"{out}: cannot write: is a folder (give a file name)")
    return resolved


def check_outputs(
    outputs: Iterable[tuple[str, PathLike | None]], inputs: Iterable[PathLike] = ()
) -> None:
    """``check_output`` for each of a command's outputs, and no two of them one file.

    Args:
        outputs: (option, path) per output (``None``: not asked for), the option naming it in
            the error.
        inputs: the paths the command reads.

    Raises:
        OutputError: an output is an input or a folder, or two outputs are one file (the same
            path under two spellings, a symlink, or a hard link).
    """
    read = list(inputs)
    seen: list[tuple[str, Path]] = []
    for option, output in outputs:
        if output is None:
            continue
        check_output(output, read)
        path = Path(output)
        for first, earlier in seen:
            if _same(path, earlier):
                raise OutputError(f"{option} {output}: the same file as {first}; give another")
        seen.append((option, path))


@contextlib.contextmanager
def atomic_output(
    output: PathLike, inputs: Iterable[PathLike] = (), *, make_parents: bool = True
) -> Iterator[Path]:
    """Yield a temporary path beside ``output``; rename it into place when the block succeeds.

    Args:
        output: the final path.
        inputs: paths the command reads; the output may not resolve to any of them.
        make_parents: create missing parent folders.

    Yields:
        The temporary path to write (in the same folder, so the rename is atomic).

    Raises:
        OutputError: the output is an input or a folder, or an OS error occurred while writing,
            syncing or renaming (the temporary file is removed and the old output, if any, is
            left as it was).
    """
    final = check_output(output, inputs)
    shown = Path(output)
    stem = final.name[:_TMP_STEM_CHARS]
    tmp = final.with_name(f".{stem}.{secrets.token_hex(4)}{TMP_SUFFIX}")
    try:
        if make_parents:
            final.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{shown}: cannot create folder: {describe_os_error(exc)}") from None
    try:
        yield tmp
        _fsync(tmp)
        os.replace(tmp, final)
    except OSError as exc:
        _discard(tmp)
        raise OutputError(f"{shown}: cannot write: {describe_os_error(exc)}") from None
    except BaseException:
        _discard(tmp)
        raise


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _discard(path: Path) -> None:
    with contextlib.suppress(OSError):
        path.unlink()


class _RecordingFile(io.FileIO):
    """A binary file that remembers the last OS error of a write (libraries may rewrap it)."""

    last_error: OSError | None = None

    def write(self, data: Any) -> int:
        try:
            return super().write(data)
        except OSError as exc:
            self.last_error = exc
            raise


def write_with(
    output: PathLike,
    write: Callable[[BinaryIO], object],
    inputs: Iterable[PathLike] = (),
) -> Path:
    """Call ``write(file)`` on a temporary file inside :func:`atomic_output`.

    A library that turns the OS error of a write into its own exception (polars reports a full
    disk as ``ComputeError``) still yields an :class:`OutputError` naming the OS reason.

    Returns:
        The output path as given.

    Raises:
        OutputError: see :func:`atomic_output`.
    """
    with atomic_output(output, inputs) as tmp:
        fh = _RecordingFile(tmp, "wb")
        try:
            with fh:
                write(fh)
        except OSError:
            raise
        except Exception:
            if fh.last_error is None:
                raise
            raise fh.last_error from None
    return Path(output)


def write_parquet(
    frame: pl.DataFrame,
    output: PathLike,
    inputs: Iterable[PathLike] = (),
    metadata: Mapping[str, str] | None = None,
) -> Path:
    """Write ``frame`` as Parquet through :func:`atomic_output`.

    Args:
        frame: the table.
        output: the Parquet file.
        inputs: paths the command reads (the output may not be one of them).
        metadata: key/values for the Parquet footer.

    Returns:
        The output path as given.

    Raises:
        OutputError: see :func:`atomic_output`.
    """
    meta = dict(metadata) if metadata else None
    return write_with(output, lambda fh: frame.write_parquet(fh, metadata=meta), inputs)


def write_text(
    text: str, output: PathLike, inputs: Iterable[PathLike] = (), encoding: str = "utf-8"
) -> Path:
    """Write ``text`` through :func:`atomic_output`.

    Returns:
        The output path as given.

    Raises:
        OutputError: see :func:`atomic_output`.
    """
    return write_with(output, lambda fh: fh.write(text.encode(encoding)), inputs)
