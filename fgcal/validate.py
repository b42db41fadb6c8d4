"""Typed readers for values that come from users' files: the one input-validation layer of fgcal.

Every loader and importer (``io/``), and the from-dict parsers of ``vision/`` (cameras, boards, marker
maps), turn parsed YAML / CSV / XML values into checked Python and numpy values with these functions, so a
new key cannot forget a check. Each reader takes the value, ``where`` (the file and key or row, as the
message should name it) and ``error`` (the fgcal error type to raise, e.g. ``DatasetError``), and raises
``error`` with one line naming ``where``, what was expected and (shortened) what was found.

What is checked, in one place:

- numbers: real numbers only (no booleans, no strings, no ``None``), finite, optional bounds;
- integers: no silent truncation (``1280.7`` is an error, ``1280.0`` is 1280), at most 2**53 in size;
- arrays: nested lists of an exact shape, counted *before* numpy sees them (a YAML alias bomb or a
  million-element list in place of 3 numbers cannot allocate memory);
- sizes and counts: bounded (:data:`MAX_COUNT`), so a board or a list cannot ask for gigabytes;
- marker ids: integers within the ArUco dictionary's range;
- rigid transforms: orthonormal rotation with det +1 and last row ``0 0 0 1`` within
  :data:`RIGID_TOLERANCE`; unit quaternions within :data:`QUATERNION_TOLERANCE`;
- paths named inside a dataset: relative, no NUL byte, staying inside the dataset folder;
- text files: size limit, UTF-8 (or UTF-16 with a BOM), CSV fields of bounded length.

This module sits with ``errors`` at the bottom of the layer order (it imports only numpy and
:mod:`fgcal.errors`), so ``vision`` and ``io`` can both use it.
"""

from __future__ import annotations

import csv
import difflib
import io
import math
from collections.abc import Iterable, Sequence
from enum import Enum, StrEnum
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from fgcal.errors import FgcalError

#: largest rotation error ``max|RᵀR − I|`` (and last-row error) a "rigid" 4x4 transform may have
RIGID_TOLERANCE = 1e-6
#: largest ``| |q| − 1 |`` of a unit quaternion
QUATERNION_TOLERANCE = 1e-3
#: largest integer magnitude accepted (floats represent every integer up to here exactly)
MAX_INT = 2**53
#: largest count (list length, board squares, ids, image side in px, rows) a file may ask for
MAX_COUNT = 1_000_000
#: largest text file fgcal reads (dataset.yaml, samples.csv, corners.csv, robot files, URDFs) [bytes]
MAX_TEXT_BYTES = 256 * 1024 * 1024
#: longest CSV field [characters]
MAX_CSV_FIELD = 4096
#: how much of a bad value an error message shows [characters]
SHOW_CHARS = 80
#: deepest element nesting of an XML file (URDF) fgcal reads; real URDFs nest 5-8 levels (robot / link / visual /
#: geometry / mesh), and ElementTree's writer recurses once per level (100,000 levels: a RecursionError)
MAX_XML_DEPTH = 64

Error = type[FgcalError]
E = TypeVar("E", bound=Enum)


class Auto(Enum):
    """An option's value ``"auto"``: the data choose it (by cross-validation). The options' parse functions turn the
    spelling into :data:`AUTO` once (:func:`parse_auto`); below them the code asks ``value is AUTO``, never compares
    the text. Results record it by its spelling (``value``)."""

    AUTO = "auto"

    def __repr__(self) -> str:          # as its spelling: cache keys and messages read as before
        return repr(self.value)

    def __str__(self) -> str:
        return self.value


#: the parsed option value ``"auto"``
AUTO = Auto.AUTO


def parse_auto(value: Any) -> Any:
    """:data:`AUTO` for the spelling ``"auto"`` (or AUTO itself), any other value unchanged."""
    return AUTO if value is AUTO or (isinstance(value, str) and value == AUTO.value) else value


def parse_member(value: Any, choices: type[E], where: str, error: Error) -> E:
    """The member of the enum ``choices`` spelled ``value`` (its ``value``; a member is returned as it is): the one
    parse of an option's spelling into its type. Anything else raises ``error``: ``"<where> must be one of
    (<spellings>), got <value>"``."""
    if isinstance(value, choices):
        return value
    if isinstance(value, str):
        try:
            return choices(value)          # the enum's own lookup by value (a dict)
        except ValueError:
            pass
    raise error(f"{where} must be one of {tuple(m.value for m in choices)}, got {show(value)}")


class Spelling(StrEnum):
    """An option whose values are names (a loss, a DH convention, a board's features): each member equals its
    spelling (``value``, what files and results write) and reads as it (``repr``, ``str``), so digests, messages and
    callers that pass the text see no difference; below the parse functions the code asks ``value is Member``."""

    def __repr__(self) -> str:
        return repr(self.value)

    def __str__(self) -> str:
        return self.value


def show(value: Any, limit: int = SHOW_CHARS) -> str:
    """A short one-line ``repr`` of ``value`` for messages (never walks more than ``limit`` characters' worth)."""
    if isinstance(value, str | np.str_):
        value = str(value)
    if isinstance(value, list | tuple) and len(value) > 8:
        text = f"[{', '.join(show(v, 16) for v in value[:4])}, ... {len(value)} items]"
    elif isinstance(value, dict) and len(value) > 8:
        text = f"{{... {len(value)} keys}}"
    elif isinstance(value, str) and len(value) > limit:
        text = repr(value[:limit]) + "..."
    elif isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 64:
        text = f"an integer of about {int(value.bit_length() * 0.30103)} digits"
    else:
        try:
            text = repr(value)
        except (RecursionError, ValueError):
            text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _type_name(value: Any) -> str:
    return {bool: "a boolean", str: "text", type(None): "nothing (null)", list: "a list", dict: "a mapping"}.get(
        type(value), type(value).__name__)


# ---------------------------------------------------------------------------------------------------------
# scalars

def number(value: Any, where: str, error: Error, *, low: float | None = None, high: float | None = None,
           positive: bool = False, nonnegative: bool = False, unit: str = "") -> float:
    """A finite real number (int or float, not bool / str / None), optionally bounded.

    Args:
        low, high: inclusive bounds; positive: must be > 0; nonnegative: must be >= 0.
        unit: appended to messages (e.g. ``"m"``).
    """
    u = f" [{unit}]" if unit else ""
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise error(f"{where}: expected a number{u}, got {_type_name(value)} {show(value)}")
    try:
        x = float(value)
    except OverflowError:
        raise error(f"{where}: number too large{u}: {show(value)}") from None
    if not math.isfinite(x):
        raise error(f"{where}: expected a finite number{u}, got {x}")
    if positive and not x > 0:
        raise error(f"{where}: must be > 0{u}, got {show(value)}")
    if nonnegative and not x >= 0:
        raise error(f"{where}: must be >= 0{u}, got {show(value)}")
    if (low is not None and x < low) or (high is not None and x > high):
        raise error(f"{where}: must be in [{low if low is not None else '-inf'}, "
                    f"{high if high is not None else 'inf'}]{u}, got {show(value)}")
    return x


def integer(value: Any, where: str, error: Error, *, low: int | None = None, high: int | None = None) -> int:
    """An integer (an int, or a float with no fractional part: ``1280.0``; never truncated), bounded.

    Magnitudes above :data:`MAX_INT` are refused whatever ``low`` / ``high`` say.
    """
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise error(f"{where}: expected an integer, got {_type_name(value)} {show(value)}")
    if isinstance(value, float | np.floating):
        if not math.isfinite(value) or value != math.floor(value):
            raise error(f"{where}: expected an integer, got {show(value)}")
        if abs(value) > MAX_INT:
            raise error(f"{where}: integer too large: {show(value)}")
        value = int(value)
    value = int(value)
    if abs(value) > MAX_INT:
        raise error(f"{where}: integer too large: {show(value)}")
    if (low is not None and value < low) or (high is not None and value > high):
        raise error(f"{where}: must be an integer in {low if low is not None else '-inf'}.."
                    f"{high if high is not None else 'inf'}, got {value}")
    return value


def count(value: Any, where: str, error: Error, *, low: int = 1, high: int = MAX_COUNT) -> int:
    """A bounded count (sizes in px, squares of a board, rows, ...): an integer in ``low..high``."""
    return integer(value, where, error, low=low, high=high)


def length(value: Any, where: str, error: Error, *, high: float = 1e3) -> float:
    """A positive, finite length [m] no larger than ``high`` (1 km)."""
    return number(value, where, error, positive=True, high=high, unit="m")


def sigma(value: Any, where: str, error: Error, *, allow_zero: bool = False, unit: str = "") -> float:
    """A standard deviation: finite and > 0 (or >= 0 with ``allow_zero``: an exactly known quantity)."""
    return number(value, where, error, positive=not allow_zero, nonnegative=allow_zero, unit=unit)


def marker_id(value: Any, where: str, error: Error, n_ids: int, dictionary: str = "the dictionary") -> int:
    """An ArUco marker id ``0..n_ids-1`` of ``dictionary``. Integer-valued strings (mapping keys) are accepted."""
    if isinstance(value, str) and value.strip().lstrip("+-").isdigit() and len(value) < 20:
        value = int(value)
    i = integer(value, where, error)
    if not 0 <= i < n_ids:
        raise error(f"{where}: marker id {i} is not in {dictionary} (ids 0..{n_ids - 1})")
    return i


def text(value: Any, where: str, error: Error, *, max_len: int = 4096, allow_empty: bool = False) -> str:
    """A string (a YAML scalar that is text) without NUL or line breaks, at most ``max_len`` characters."""
    if not isinstance(value, str):
        raise error(f"{where}: expected text, got {_type_name(value)} {show(value)}")
    if not value and not allow_empty:
        raise error(f"{where}: must not be empty")
    if len(value) > max_len:
        raise error(f"{where}: text longer than {max_len} characters")
    if any(not (c.isprintable() or c == " ") for c in value):
        raise error(f"{where}: contains control characters (NUL, line break, ...): {show(value)}")
    return value


def choice(value: Any, choices: Sequence[Any], where: str, error: Error) -> Any:
    """``value`` if it is one of ``choices`` (compared with ``==``, same type), else ``error``."""
    for c in choices:
        if type(c) is type(value) and c == value:
            return value
    raise error(f"{where}: expected one of {list(choices)}, got {show(value)}")


def kind(value: Any, kinds: Sequence[str], where: str, error: Error) -> str:
    """A type tag (``target.type``, ``calibration_board.type``, ...): text that is one of ``kinds``.

    A list, mapping or number in its place (``type: [charuco]``) is ``error`` naming ``where``, never a raw
    ``TypeError`` from a lookup in a table of types."""
    if not isinstance(value, str):
        raise error(f"{where}: expected one of {list(kinds)} (text), got {_type_name(value)} {show(value)}")
    if value not in kinds:
        close = difflib.get_close_matches(value, list(kinds), n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise error(f"{where}: expected one of {list(kinds)}, got {show(value)}{hint}")
    return value


def mapping(value: Any, where: str, error: Error, *, known: Iterable[str] | None = None) -> dict:
    """A mapping; with ``known``, keys outside it are an error (:func:`allowed_keys`)."""
    if not isinstance(value, dict):
        raise error(f"{where}: expected a mapping, got {_type_name(value)} {show(value)}")
    if known is not None:
        allowed_keys(value, known, where, error)
    return value


def allowed_keys(value: dict, allowed: Iterable[str], where: str, error: Error) -> dict:
    """``value`` if every key is in ``allowed``, else ``error`` naming ``where`` (the file and block), the first
    unknown key, the closest allowed key (difflib) and the allowed keys: a misspelt or unsupported key is
    never silently ignored. The one allowed-keys check of every parser."""
    allowed = sorted({str(a) for a in allowed})
    unknown = [k for k in value if not (isinstance(k, str) and k in allowed)]
    if not unknown:
        return value
    key = unknown[0]
    close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6) if isinstance(key, str) else []
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    more = f" (and {len(unknown) - 1} more)" if len(unknown) > 1 else ""
    raise error(f"{where}: unknown key {show(key, 40)}{hint}{more}; allowed keys: {', '.join(allowed)}")


def sequence(value: Any, where: str, error: Error, *, low: int = 0, high: int = MAX_COUNT) -> list:
    """A list of ``low..high`` items."""
    if not isinstance(value, list | tuple):
        raise error(f"{where}: expected a list, got {_type_name(value)} {show(value)}")
    if not low <= len(value) <= high:
        raise error(f"{where}: expected {low}..{high} items, got {len(value)}")
    return list(value)


# ---------------------------------------------------------------------------------------------------------
# arrays and transforms

def float_array(value: Any, shape: tuple[int | None, ...], where: str, error: Error) -> np.ndarray:
    """Nested lists of numbers with ``shape`` (``None`` = any length up to :data:`MAX_COUNT`) -> finite floats.

    The nesting is walked and counted before numpy is called, so a list of a million items (or a YAML alias
    bomb) where three numbers were expected fails at once instead of allocating memory.
    """
    if isinstance(value, np.ndarray):
        value = value.tolist() if value.size <= MAX_COUNT else None
    flat: list[float] = []
    dims = _walk_array(value, shape, where, error, flat, 0)
    return np.array(flat, dtype=float).reshape(dims)


def _walk_array(value: Any, shape: tuple[int | None, ...], where: str, error: Error, flat: list,
                depth: int) -> tuple[int, ...]:
    if depth == len(shape):
        if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
            raise error(f"{where}: expected numbers ({_describe(shape)}), got {_type_name(value)} {show(value)}")
        if isinstance(value, float | np.floating) and not math.isfinite(value):
            raise error(f"{where}: contains NaN or inf ({value}); expected finite numbers")
        flat.append(number(value, where, error))
        return ()
    want = shape[depth]
    if not isinstance(value, list | tuple):
        raise error(f"{where}: expected {_describe(shape)}, got {_type_name(value)} {show(value)}")
    if (want is not None and len(value) != want) or len(value) > MAX_COUNT:
        raise error(f"{where}: expected {_describe(shape)}, got shape {_apparent_shape(value, depth)}")
    inner: tuple[int, ...] | None = None
    for k, item in enumerate(value):
        dims = _walk_array(item, shape, f"{where}[{k}]" if depth == 0 and len(shape) > 1 else where, error, flat,
                           depth + 1)
        if inner is not None and dims != inner:
            raise error(f"{where}: rows of different lengths ({inner[0] if inner else 0} and "
                        f"{dims[0] if dims else 0})")
        inner = dims
        if len(flat) > MAX_COUNT:
            raise error(f"{where}: more than {MAX_COUNT} numbers")
    if inner is None:
        inner = tuple(s or 0 for s in shape[depth + 1:])
    return (len(value), *inner)


def _apparent_shape(value: Any, depth: int) -> str:
    """The shape numpy would see at this level, e.g. ``(5,)`` (first items only; a bad row says ``row k``)."""
    dims = []
    while isinstance(value, list | tuple) and len(dims) < 4:
        dims.append(len(value))
        if not value:
            break
        value = value[0]
    text = f"({dims[0]},)" if len(dims) == 1 else f"({', '.join(map(str, dims))})"
    return text if depth == 0 else f"{text} in a row"


def _describe(shape: tuple[int | None, ...]) -> str:
    if len(shape) == 0:
        return "a number"
    if len(shape) == 1:
        return "a list of numbers" if shape[0] is None else f"{shape[0]} numbers"
    return "a " + "x".join("n" if s is None else str(s) for s in shape) + " array of numbers"


def rigid_transform(T: Any, where: str, error: Error, tol: float = RIGID_TOLERANCE) -> np.ndarray:
    """A (4, 4) rigid transform: rotation orthonormal with det +1, last row ``0 0 0 1`` (within ``tol``)."""
    T = float_array(T, (4, 4), where, error)
    R = T[:3, :3]
    with np.errstate(over="ignore", invalid="ignore"):   # 1e300 entries: not rigid, no warning
        err, det = float(np.abs(R.T @ R - np.eye(3)).max()), float(np.linalg.det(R))
    if not err <= tol or not det > 0:
        raise error(f"{where}: not a rigid transform (rotation part not orthonormal with det +1: "
                    f"max|RᵀR - I| = {err:.3g}, det = {det:.6g})")
    if np.abs(T[3] - [0, 0, 0, 1]).max() > tol:
        raise error(f"{where}: not a rigid transform (last row must be 0 0 0 1, got {T[3].tolist()})")
    return T


def unit_quaternion(q: Any, where: str, error: Error, tol: float = QUATERNION_TOLERANCE) -> np.ndarray:
    """4 numbers ``[w, x, y, z]`` of norm 1 (within ``tol``), returned normalised."""
    q = float_array(q, (4,), where, error)
    with np.errstate(over="ignore"):
        n = float(np.linalg.norm(q))
    if not abs(n - 1) <= tol:
        raise error(f"{where}: quaternion norm is {n:.6g}, expected 1 (w, x, y, z order)")
    return q / n


# ---------------------------------------------------------------------------------------------------------
# structure

def xml_depth(root: Any, where: str, error: Error, *, max_depth: int = MAX_XML_DEPTH) -> int:
    """The element nesting depth of a parsed XML tree (``xml.etree`` element), walked without recursion;
    deeper than ``max_depth`` is ``error`` naming ``where`` and the first too-deep element's path."""
    stack = [(root, 1, root.tag)]
    deepest = 0
    while stack:
        el, depth, trail = stack.pop()
        deepest = max(deepest, depth)
        if depth > max_depth:
            raise error(f"{where}: elements nested {depth} levels deep (at {show(trail, 120)}); fgcal reads at most "
                        f"{max_depth}")
        stack.extend((child, depth + 1, f"{trail}/{child.tag}" if depth < 4 else trail.removesuffix("/...") + "/...")
                     for child in el)
    return deepest


def tree_cycle(parent_of: dict[str, str]) -> list[str] | None:
    """A cycle of a child -> parent map (URDF links, frames), or None: the nodes on it, in walking order.

    Iterative and linear in the number of nodes, so a long chain is no RecursionError and a cycle no hang."""
    state: dict[str, int] = {}             # 1: on the current walk, 2: reaches a root
    for start in parent_of:
        walk: list[str] = []
        node: str | None = start
        while node is not None and state.get(node) is None:
            state[node] = 1
            walk.append(node)
            node = parent_of.get(node)
        if node is not None and state[node] == 1:
            return walk[walk.index(node):]
        for n in walk:
            state[n] = 2
    return None


# ---------------------------------------------------------------------------------------------------------
# paths and files

def relative_path(value: Any, root: Path, where: str, error: Error) -> Path:
    """A file named inside ``root`` (e.g. an image under ``images/``): relative, no NUL, not leaving ``root``.

    Returns ``root / value``. ``..`` components that would leave ``root`` and absolute paths are errors.
    """
    name = text(value, where, error, max_len=1024)
    p = Path(name)
    drive = len(name) > 2 and name[0].isalpha() and name[1] == ":" and name[2] in "/\\"   # C:/ or C:\\
    if p.is_absolute() or name.startswith(("/", "\\")) or drive:
        raise error(f"{where}: {show(name)} must be a path relative to {root}")
    depth = 0
    for part in p.parts:
        depth += -1 if part == ".." else (0 if part == "." else 1)
        if depth < 0:
            raise error(f"{where}: {show(name)} leaves the folder {root} ('..')")
    return root / p


def read_text(path: Path, error: Error, *, what: str = "file", max_bytes: int = MAX_TEXT_BYTES) -> str:
    """A text file: UTF-8 (a BOM is dropped) or UTF-16 with a BOM; ``error`` naming ``path`` on any problem."""
    path = Path(path)
    try:
        if "\x00" in str(path):
            raise error(f"{path}: a path cannot contain a NUL byte")
        size = path.stat().st_size
        if size > max_bytes:
            raise error(f"{path}: {what} of {size} bytes is larger than the {max_bytes} bytes fgcal reads")
        data = path.read_bytes()
    except FileNotFoundError:
        raise error(f"{path}: {what} not found") from None
    except IsADirectoryError:
        raise error(f"{path}: is a folder, expected a {what}") from None
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc.strerror or exc})") from None
    return decode_text(data, path, error)


def decode_text(data: bytes, path: Path | str, error: Error) -> str:
    """Bytes of a text file -> str (UTF-8, UTF-8 with BOM, UTF-16 with BOM); ``error`` if not text."""
    try:
        if data.startswith((b"\xff\xfe", b"\xfe\xff")):
            return data.decode("utf-16")
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start} is 0x{data[exc.start]:02x}); save it as UTF-8")\
            from None


def read_csv(path: Path, error: Error, *, what: str = "CSV file", delimiter: str = ",") -> list[tuple[int, list[str]]]:
    """Rows of a CSV file as ``(line number, cells)``, blank rows dropped; fields longer than
    :data:`MAX_CSV_FIELD`, NUL bytes and malformed quoting are ``error`` naming the line."""
    body = read_text(path, error, what=what)
    if "\x00" in body:
        line = body[: body.index("\x00")].count("\n") + 1
        raise error(f"{path} line {line}: contains a NUL byte (not a text CSV file?)")
    reader = csv.reader(io.StringIO(body), delimiter=delimiter, strict=True)
    rows: list[tuple[int, list[str]]] = []
    old = csv.field_size_limit()
    try:
        csv.field_size_limit(MAX_CSV_FIELD)
        while True:
            start = reader.line_num + 1          # a quoted field may span lines: name the row's first line
            try:
                row = next(reader)
            except StopIteration:
                break
            except csv.Error as exc:
                raise error(f"{path} line {reader.line_num}: not valid CSV ({exc}; fields are at most "
                            f"{MAX_CSV_FIELD} characters)") from None
            if "".join(row).strip():            # some cell is not blank
                rows.append((start, row))
    finally:
        csv.field_size_limit(old)
    return rows


def number_cell(cell: str, where: str, error: Error, what: str = "a number") -> float:
    """A CSV cell holding a finite number (``where`` names file, line and column)."""
    s = cell.strip()
    try:
        x = float(s) if len(s) <= 64 else math.nan
    except ValueError:
        raise error(f"{where}: expected {what}, got {show(s)}") from None
    if not math.isfinite(x):
        raise error(f"{where}: expected {what} (finite), got {show(s)}")
    return x


def integer_cell(cell: str, where: str, error: Error, *, low: int | None = None, high: int | None = None) -> int:
    """A CSV cell holding an integer (``3`` or ``3.0``, never ``3.5`` or ``1e300``)."""
    return integer(number_cell(cell, where, error, "an integer"), where, error, low=low, high=high)
