"""Physical plausibility of observations at the tracks boundary.

A log format without checksums (ROS 1 bags, ROS 2 sqlite3 bags, MCAP written without chunk
CRCs) turns one flipped bit into a position off by 1e21 m or a speed of 1e39 m/s that still
decodes; a CSV can hold 1e308 or an empty id. :func:`check_observations` looks at every raw
sample before resampling and flags:

- a null or empty agent id, or episode id;
- ``|x|`` or ``|y|`` above :attr:`Limits.position_max_m`;
- a reported speed ``hypot(vx, vy)`` above :attr:`Limits.speed_max_mps`;
- a jump between consecutive samples of one agent longer than
  ``speed_max_mps * dt + jump_slack_m``;
- a change of reported velocity larger than ``accel_max_mps2 * dt + velocity_slack_mps``;
- a sample off the path its two neighbours imply (linear interpolation between them, or
  extrapolation at a track's ends) by more than a vehicle within ``accel_max_mps2`` can
  deviate plus ``position_slack_m`` (``velocity_slack_mps`` for reported velocities): one bad
  sample among good ones at 10 Hz shows from about 1 m (0.5 m/s² × 0.01 s² is what braking
  hard allows).

A jump or velocity step is blamed on the sample that disagrees with both neighbours (a spike);
at the ends of a track, on the end sample when its neighbour agrees with the rest; a lone step
inside a track on the sample after it. A deviation is blamed on the sample whose deviation is
the largest among its neighbours'. Values that are NaN, infinite or missing are left to
the tracks validation (``stylepredict.tracks.validate_raw``), which already refuses them.

By default flagged samples are dropped and named in one warning per file (file, topic,
agent, field, value); past :attr:`Limits.max_bad_fraction` of the rows the file fails;
with ``strict`` the first flagged sample fails it. The limits are stated in
``stylepredict/schemas/README.md`` and can be overridden per call or, for a whole command, with
:func:`using_limits`.

The same pass normalises ``agent_type`` (``stylepredict.tracks.agent_types``).

:func:`check_time_unit` refuses a seconds column that holds milliseconds, microseconds or
nanoseconds, judged by the median step between an agent's consecutive samples.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator
from dataclasses import dataclass, fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np
import polars as pl

from stylepredict.errors import ConfigError, TracksError

if TYPE_CHECKING:
    from stylepredict.tracks._codes import Codes

__all__ = [
    "DEFAULT_LIMITS",
    "TIME_UNITS",
    "ImplausibleDataError",
    "Limits",
    "PlausibilityResult",
    "TimeUnitError",
    "check_observations",
    "check_time_unit",
    "current_limits",
    "parse_limits",
    "using_limits",
]


class ImplausibleDataError(TracksError):
    """Observations break the physical limits (past the threshold, or any with ``strict``)."""


class TimeUnitError(TracksError):
    """A time column said to be in seconds holds another unit."""


@dataclass(frozen=True)
class Limits:
    """Physical bounds for road vehicles (all overridable).

    Attributes:
        position_max_m: largest ``|x|`` or ``|y|`` [m]; 1e7 m admits UTM northings.
        speed_max_mps: largest speed, reported or implied by a jump [m/s] (100 m/s = 360 km/h).
        accel_max_mps2: largest change of reported velocity per second [m/s²] (3 g).
        jump_slack_m: position noise allowed on top of ``speed_max_mps * dt`` [m].
        position_slack_m: position noise allowed in the deviation from the neighbours' path [m].
        velocity_slack_mps: velocity noise allowed on top of ``accel_max_mps2 * dt`` [m/s].
        max_bad_fraction: fraction of a file's rows that may be dropped before it fails.
        min_bad_rows: a file never fails for this many flagged rows or fewer (a short file's
            few flagged samples would otherwise be a large fraction).
        noise_factor: the deviation tests allow a noisy track more: their slack is at least
            this many times the track's own noise scale (the median deviation of its samples
            from their neighbours' path, as a Gaussian standard deviation), so that position
            noise a tracker or a GNSS receiver gives is not taken for spikes; ``inf`` or a
            value below 1 is not meaningful, a large one passes any noise.
        strict: fail on the first flagged sample instead of dropping.
        max_time_step_s: a median step between consecutive samples above this [s] means the
            time column is not in seconds.
    """

    position_max_m: float = 1.0e7
    speed_max_mps: float = 100.0
    accel_max_mps2: float = 30.0
    jump_slack_m: float = 2.0
    position_slack_m: float = 1.0
    velocity_slack_mps: float = 2.0
    max_bad_fraction: float = 0.01
    min_bad_rows: int = 10
    noise_factor: float = 6.0
    strict: bool = False
    max_time_step_s: float = 10.0


DEFAULT_LIMITS = Limits()
_CURRENT: contextvars.ContextVar[Limits] = contextvars.ContextVar(
    "stylepredict_plausibility_limits", default=DEFAULT_LIMITS
)
#: Passes of spike removal: a second pass catches a spike hidden next to another one.
_PASSES = 3
#: Flagged samples named in the warning (the rest are counted).
_NAMED = 3
#: Interior samples a track needs before its own noise scale widens the slack (fewer: a
#: spike would dominate the median).
_MIN_NOISE_SAMPLES = 10


def current_limits() -> Limits:
    """The limits in force (those of the innermost :func:`using_limits`, else the defaults)."""
    return _CURRENT.get()


@contextlib.contextmanager
def using_limits(limits: Limits) -> Iterator[Limits]:
    """Make ``limits`` the ones every check in this context uses."""
    token = _CURRENT.set(limits)
    try:
        yield limits
    finally:
        _CURRENT.reset(token)


def parse_limits(items: list[str], base: Limits | None = None, strict: bool = False) -> Limits:
    """Limits from ``name=value`` strings (the CLI's ``--limit``), on top of ``base``.

    Raises:
        ConfigError: an unknown name or a value that is not a positive number.
    """
    out = base or DEFAULT_LIMITS
    names = {f.name for f in fields(Limits)} - {"strict"}
    for item in items:
        name, _, value = item.partition("=")
        name = name.strip().replace("-", "_")
        if name not in names:
            raise ConfigError(f"--limit {item!r}: unknown limit (one of {sorted(names)})")
        try:
            number = float(value)
        except ValueError:
            raise ConfigError(f"--limit {item!r}: {value!r} is not a number") from None
        if not number > 0:
            raise ConfigError(f"--limit {item!r}: must be positive")
        changes: dict[str, Any] = {name: number}
        out = replace(out, **changes)
    return replace(out, strict=True) if strict else out


@dataclass
class PlausibilityResult:
    """What :func:`check_observations` kept and what it said.

    Attributes:
        frame: the observations without the flagged samples (input order kept).
        dropped: how many samples were dropped.
        warning: one line naming file, topic, agents, fields and values ("" if none).
    """

    frame: pl.DataFrame
    dropped: int
    warning: str


class _Labels:
    """One string per row, held as codes into a short list (an object array of strings costs
    about 1 ms per 75 000 rows to fill, on every clean file)."""

    def __init__(self, n: int) -> None:
        self.codes = np.zeros(n, np.int16)
        self.texts = [""]

    def set(self, where: np.ndarray, text: str) -> None:
        if text not in self.texts:
            self.texts.append(text)
        self.codes[where] = self.texts.index(text)

    def __getitem__(self, row: int) -> str:
        return self.texts[int(self.codes[row])]


def _where(file: str | None, topic: str | None) -> str:
    parts = [f"file {file}" if file else "", f"topic {topic}" if topic else ""]
    return ", ".join(p for p in parts if p) or "input"


def _seconds(df: pl.DataFrame, time_col: str) -> np.ndarray:
    if time_col == "stamp_ns":
        ns = df[time_col].cast(pl.Int64).to_numpy()
        return (ns - ns.min()).astype(np.float64) / 1e9 if ns.size else ns.astype(np.float64)
    return df[time_col].cast(pl.Float64).to_numpy()


def _opt(df: pl.DataFrame, col: str) -> np.ndarray:
    if col not in df.columns:
        return np.full(df.height, np.nan)
    return df[col].cast(pl.Float64).fill_null(np.nan).to_numpy()


def _blank(s: pl.Series, codes: Codes) -> np.ndarray:
    """Per row, whether ``s`` is null or blank (judged once per distinct value)."""
    words = s.gather(pl.Series(codes.first))
    blank = (words.is_null() | (words.str.strip_chars() == "")).to_numpy()
    out: np.ndarray = blank[codes.codes]
    return out


def _track_order(idx: np.ndarray, codes: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The rows ``idx`` sorted by track code, then time, ties in row order:
    ``idx[np.lexsort((t[idx], codes[idx]))]``, by one sort of the integer codes where each
    track's times already ascend (a log's usual order; 3× faster)."""
    c = codes[idx]
    by_track = idx[np.argsort(c, kind="stable")]
    ts = t[by_track]
    same = codes[by_track[1:]] == codes[by_track[:-1]]
    if not bool((same & (ts[1:] < ts[:-1])).any()):
        return by_track
    return idx[np.lexsort((t[idx], c))]


def check_observations(
    df: pl.DataFrame,
    *,
    file: str | None = None,
    topic: str | None = None,
    time_col: str = "t",
    limits: Limits | None = None,
) -> PlausibilityResult:
    """Flag physically impossible samples; drop them, or fail (see the module docstring).

    Args:
        df: raw observations with ``agent_id``, ``x``, ``y``, the time column and optionally
            ``vx``, ``vy`` and ``episode_id``.
        file: the source file, for messages.
        topic: the topic (or table), for messages.
        time_col: ``"t"`` [s] or ``"stamp_ns"`` [ns].
        limits: the bounds (default: :func:`current_limits`).

    Returns:
        The kept rows, the number dropped and the warning.

    Raises:
        ImplausibleDataError: ``strict`` and a sample is flagged, or more than
            ``max_bad_fraction`` of the rows are.
    """
    from stylepredict.tracks._codes import first_appearance_codes  # (numba: loaded lazily)
    from stylepredict.tracks.agent_types import normalise_agent_types

    lim = limits or current_limits()
    df = normalise_agent_types(df)
    n = df.height
    if n == 0:
        return PlausibilityResult(df, 0, "")
    ids = df["agent_id"].cast(pl.String)
    agents = first_appearance_codes(ids)
    null_id = _blank(ids, agents)
    codes = agents.codes  # of the tracks: (episode, agent)
    if "episode_id" in df.columns:  # an empty episode id would make a stray episode of its own
        eps = df["episode_id"].cast(pl.String)
        episodes = first_appearance_codes(eps)
        null_ep = _blank(eps, episodes) & ~null_id
        if episodes.first.size > 1:
            codes = episodes.codes * agents.first.size + agents.codes
    else:
        null_ep = np.zeros(n, bool)
    x, y = _opt(df, "x"), _opt(df, "y")
    vx, vy = _opt(df, "vx"), _opt(df, "vy")
    t = _seconds(df, time_col) if time_col in df.columns else np.zeros(n)
    with np.errstate(invalid="ignore", over="ignore"):
        far = (np.abs(x) > lim.position_max_m) | (np.abs(y) > lim.position_max_m)
        speed = np.hypot(vx, vy)
        fast = speed > lim.speed_max_mps
    reason, field_name = _Labels(n), _Labels(n)
    value = np.full(n, np.nan)
    flagged = null_id | null_ep | far | fast
    reason.set(null_id, "null agent id")
    field_name.set(null_id, "agent_id")
    reason.set(null_ep, "null episode id")
    field_name.set(null_ep, "episode_id")
    far_x = far & (np.abs(x) > lim.position_max_m)
    far_y = far & ~far_x
    reason.set(far, f"|position| > {lim.position_max_m:g} m")
    field_name.set(far_x, "x")
    field_name.set(far_y, "y")
    value[far_x], value[far_y] = x[far_x], y[far_y]
    only_fast = fast & ~far & ~null_id & ~null_ep
    reason.set(only_fast, f"speed > {lim.speed_max_mps:g} m/s")
    field_name.set(only_fast, "vx,vy")
    value[only_fast] = speed[only_fast]
    idx = np.flatnonzero(~flagged & np.isfinite(x) & np.isfinite(y) & np.isfinite(t))
    order = _track_order(idx, codes, t)  # sorted once: a pass drops, never reorders
    from stylepredict.tracks import _plausibility_kernels as kernels

    why_of = {
        kernels.OFF_PATH: ("off its neighbours' path", "x,y"),
        kernels.VELOCITY_OFF: ("velocity off its neighbours'", "vx,vy"),
        kernels.JUMP: (f"jump > {lim.speed_max_mps:g} m/s × dt", "x,y"),
        kernels.VELOCITY_STEP: (f"velocity step > {lim.accel_max_mps2:g} m/s² × dt", "vx,vy"),
    }
    for _ in range(_PASSES):
        order = order[~flagged[order]]
        if order.size < 2:
            break
        # jumps and velocity steps between consecutive samples of one track, blamed on a
        # spike, a track's odd end or the sample after a lone step (the kernels' ``_spikes``),
        # then the deviations from the neighbours' path (``deviation``); a track's first and last
        # velocity are judged by extrapolation alone, where a track that starts (a
        # tracker's or simulator's initialisation) breaks the smooth-path model without any
        # fault: only the steps judge them. One kernel does the pass (``check_pass``).
        what, val = kernels.check_pass(
            order,
            codes,
            t,
            x,
            y,
            vx,
            vy,
            float(lim.speed_max_mps),
            float(lim.jump_slack_m),
            float(lim.accel_max_mps2),
            float(lim.velocity_slack_mps),
            float(lim.position_slack_m),
            float(lim.noise_factor),
            _MIN_NOISE_SAMPLES,
        )
        pos = np.flatnonzero(what)
        if pos.size == 0:
            break
        rows = order[pos]
        flagged[rows] = True
        value[rows] = val[pos]
        for kind, (why, col) in why_of.items():
            mine = rows[what[pos] == kind]
            if mine.size:
                reason.set(mine, why)
                field_name.set(mine, col)
    n_bad = int(flagged.sum())
    if n_bad == 0:
        return PlausibilityResult(df, 0, "")
    bad_rows = np.flatnonzero(flagged)
    examples = []
    for r in bad_rows[:_NAMED]:
        agent = ids[int(r)]
        examples.append(
            f"agent {agent!r} t={t[r]:.6g} s field {field_name[r]}"
            + ("" if np.isnan(value[r]) else f" = {value[r]:.4g}")
            + f" ({reason[r]})"
        )
    more = f" (+{n_bad - _NAMED} more)" if n_bad > _NAMED else ""
    named = "; ".join(examples) + more
    where = _where(file, topic)
    fraction = n_bad / n
    if lim.strict:
        raise ImplausibleDataError(f"{where}: implausible sample (--strict): {examples[0]}")
    if fraction > lim.max_bad_fraction and n_bad > lim.min_bad_rows:
        raise ImplausibleDataError(
            f"{where}: {n_bad} of {n} samples ({fraction:.2%}) are implausible, more than "
            f"{lim.max_bad_fraction:.2%}: {named}"
        )
    warning = (
        f"WARNING {where}: dropped {n_bad} implausible sample(s) of {n} ({fraction:.3%}): {named}"
    )
    return PlausibilityResult(df.filter(pl.Series(~flagged)), n_bad, warning)


#: Units a mistaken "seconds" column is checked against: name, seconds per unit.
TIME_UNITS: tuple[tuple[str, float], ...] = (("ms", 1e-3), ("µs", 1e-6), ("ns", 1e-9))


def check_time_unit(
    df: pl.DataFrame,
    *,
    file: str | None = None,
    time_col: str = "t",
    limits: Limits | None = None,
) -> None:
    """Refuse a seconds column whose median step between an agent's samples is too long.

    Args:
        df: observations with ``agent_id`` and the time column.
        file: the source, for the message.
        time_col: the column said to hold seconds.
        limits: the bounds (``max_time_step_s``).

    Raises:
        TimeUnitError: the median step exceeds ``max_time_step_s``; the message names the unit
            the step fits (ms, µs or ns) and how to convert.
    """
    lim = limits or current_limits()
    if time_col not in df.columns or df.height < 2 or not df[time_col].dtype.is_numeric():
        return
    by = ["agent_id"] + (["episode_id"] if "episode_id" in df.columns else [])
    steps = (
        df.select(*by, pl.col(time_col).cast(pl.Float64))
        .drop_nulls()
        .sort(*by, time_col)
        .select(pl.col(time_col).diff().over(by).alias("dt"))
        .filter(pl.col("dt") > 0)["dt"]
    )
    if steps.len() == 0:
        return
    median = float(steps.median())  # type: ignore[arg-type]
    if median <= lim.max_time_step_s:
        return
    guess = next(
        (name for name, scale in TIME_UNITS if median * scale <= lim.max_time_step_s),
        TIME_UNITS[-1][0],
    )
    scale = dict(TIME_UNITS)[guess]
    raise TimeUnitError(
        f"the time column {time_col!r} should hold seconds, but its median step between an "
        f"agent's samples is {median:.6g}; it looks like {guess} (step {median * scale:.3g} s): "
        f"divide it by {1 / scale:.0e} (or give a 'frame' column instead)",
        source=file,
        field=time_col,
    )
