"""A topic's header stamps against its messages' record times (the container's log times).

An MCAP or bag keeps, besides the header stamp a message carries, the time the recorder
received it (``log_time``). Both clocks usually measure the same seconds, so between two
messages the stamps advance about as much as the log times do. What may come between them:

- **clock drift** between the machine that stamps and the one that records: at most 500 ppm
  (the kernel's slew limit under NTP), far inside any tolerance below;
- **a clock that is not wall time**: a simulator running slower or faster than real time
  (stamps in simulated time, log times in wall time; SUMO, or CARLA without rendering, run
  many times faster, a heavy sensor simulation many times slower), or a replay re-recorded
  at another ``--rate``. A clock that runs at another rate *throughout* is therefore never
  refused: it is named in a warning where it differs by more than :data:`RATE_FACTOR`;
- **bursty recording**: a message waits in a publisher's, the network's or the recorder's
  queue, so it is recorded later than its successor waited; the log times bunch up and then
  spread. :data:`LATENESS_S` bounds how much later one message may be recorded than the next.

The errors this is for cannot be told from the rate alone, so each is refused by a pattern a
clock at another rate does not make:

1. *Time unit*, from the stamps alone (as ``tracks.plausibility.check_time_unit`` does for a
   CSV's seconds column): a median step between consecutive messages above
   ``Limits.max_time_step_s`` (10 s): milliseconds written as seconds.
2. *Stuck*: every message carries one stamp while the log times advance (a stamp set once).
3. *A sub-second unit*, from the stamps alone: every ``nanosec`` below 10³ or 10⁶ while
   messages within one second carry different values: milliseconds or microseconds written
   in ``nanosec``. Stamps on whole seconds have one value per second, and valid stamps at
   any rate spread over the second. (A first form compared each step with its log time and
   mistook several publishers on one topic, and a simulator whose rate changes, for this.)
   Where the log times advance they must also agree (:data:`SUB_SECOND_AGREEMENT`): sensors
   triggered on whole seconds (PPS), their stamps all within a millisecond of the second,
   step within a second as much as their log times do, and are read.
4. *A clock jump*: a step whose stamp advances more than ``RATE_FACTOR`` times its log time
   plus ``LATENESS_S`` (an hour), the stamps ascending on both sides, in at most half of the
   steps (most steps that fast is a fast clock: the warning above). Refused by default; with
   ``on_invalid="drop"`` (``--drop-invalid``) the messages are kept and the jump named in a
   warning (the tracks then have a gap there). A lone stamp that jumps away and comes back
   is one damaged stamp, left to ``core._check_stamps`` (time goes backwards), as are the
   first and last steps (a damaged first or last stamp is dropped there with a warning).

A topic with fewer than :data:`MIN_MESSAGES` stamped messages is not tested; one whose log
times do not advance (all zero, or all one value such as the first stamp) gets the tests of
the stamps alone (1 and 3). Messages whose header stamp is unset (zero: the log time stands
in) are left out.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from stylepredict.ingest.errors import StampClockError

#: How much faster or slower than the log times the stamps may advance before a warning
#: says so; a clock jump is a step more than this many times its log time (+ LATENESS_S).
RATE_FACTOR = 10.0
#: How much later than its successor a message may be recorded [s]: queue backlogs of a
#: loaded tracker or recorder reach seconds; a clock jump of a minute or an hour is beyond.
LATENESS_S = 10.0
#: Fewer stamped messages than this in a topic are not tested (a median needs a few steps).
MIN_MESSAGES = 5
#: Test 3 (a sub-second unit) holds only where, within one second, the stamps' median step
#: is below this fraction of the log times' (where those advance): the fault makes it 1/1000
#: (1/100 for a clock 10× fast), two sensors triggered on whole seconds about 1 (a review's
#: reproducer: 1 Hz stamps at +120 µs and +480 µs, refused before).
SUB_SECOND_AGREEMENT = 1 / 30


def check_stamp_clock(
    msg_index: np.ndarray,
    stamp_ns: np.ndarray,
    log_time_ns: np.ndarray,
    *,
    file: str,
    topic: str,
    field: str = "header.stamp",
    on_invalid: Literal["raise", "drop"] = "raise",
    max_time_step_s: float | None = None,
) -> str | None:
    """Refuse header stamps in a wrong unit, stuck, or jumping against the log times.

    Args:
        msg_index: per message, its index in the topic (ascending: the log's order).
        stamp_ns: per message, its header stamp [ns] (0: unset, left out).
        log_time_ns: per message, its log (record) time [ns].
        file: the log, for the message.
        topic: the topic, for the message.
        field: the stamp's field path, for the message.
        on_invalid: ``"drop"`` turns a clock jump into a warning (the messages are kept).
        max_time_step_s: the time-unit bound [s] (default: the current plausibility limits).

    Returns:
        A warning (a clock at another rate than the log times, or a jump kept under
        ``"drop"``), or None.

    Raises:
        StampClockError: naming file, topic, the first offending message and the field.
    """
    stamped = stamp_ns != 0
    idx = np.asarray(msg_index)[stamped]
    s = np.asarray(stamp_ns, dtype=np.int64)[stamped]
    lt = np.asarray(log_time_ns, dtype=np.int64)[stamped]
    n = s.size
    if n < MIN_MESSAGES:
        return None
    ds = np.diff(s) / 1e9  # [s] (differences of int64 first: exact before the float)

    def fail(step: int, text: str) -> None:
        raise StampClockError(
            text, file=file, topic=topic, message_index=int(idx[step + 1]), field=field
        )

    # 1. the unit, from the stamps alone
    from stylepredict.tracks.plausibility import TIME_UNITS, current_limits

    if max_time_step_s is None:
        max_time_step_s = current_limits().max_time_step_s
    ahead = ds > 0
    if ahead.any() and float(np.median(ds[ahead])) > max_time_step_s:
        median = float(np.median(ds[ahead]))
        guess, scale = next(
            ((u, f) for u, f in TIME_UNITS if median * f <= max_time_step_s), TIME_UNITS[-1]
        )
        fail(
            int(np.argmax(ahead)),
            f"the stamps should count seconds, but their median step between messages is "
            f"{median:.6g} s; it looks like {guess} written as seconds (step "
            f"{median * scale:.3g} s)",
        )
    # 3. a sub-second field in a smaller unit: every nanosec part below 10³ (milliseconds)
    # or 10⁶ (microseconds), with several values within one second. Stamps on whole seconds
    # have one value per second, and valid stamps at any rate spread over the second.
    sec, sub = np.divmod(s, 10**9)
    within = np.flatnonzero((np.diff(sec) == 0) & (np.diff(sub) != 0))
    dl = np.diff(lt) / 1e9
    if within.size and lt.max() != lt.min():
        # where the log times advance, they must agree: in the fault the stamps step a
        # thousandth of the log times within a second (at rates within RATE_FACTOR, below
        # 1/100); sensors triggered on whole seconds step as much as their log times do
        dl_within = dl[within]
        ahead_within = dl_within > 0
        if ahead_within.any():
            ratio = ds[within][ahead_within] / dl_within[ahead_within]
            if float(np.median(ratio)) >= SUB_SECOND_AGREEMENT:
                within = within[:0]
    for limit, unit in ((10**3, "milliseconds"), (10**6, "microseconds")):
        if within.size and int(sub.max()) < limit:
            fail(
                int(within[0]),
                f"every stamp's nanosec is below {limit:,} (largest {int(sub.max()):,}) "
                f"while messages within one second differ: {unit} written in nanosec?",
            )
    if lt.max() == lt.min():
        return None
    # 2. stuck
    if s.max() == s.min():
        fail(
            0,
            f"the stamps do not advance: all {n} messages carry {s[0] / 1e9:.9f} s while "
            f"their log times span {(lt.max() - lt.min()) / 1e9:.6g} s (a stamp set once "
            "and never updated?)",
        )
    # 4. a clock jump: a few steps far beyond their log time, the stamps ascending around it
    fast = ds > RATE_FACTOR * np.maximum(dl, 0.0) + LATENESS_S
    jump = fast.copy()
    jump[[0, -1]] = False  # the first and last steps: core._check_stamps' edge test
    jump[1:-1] &= (ds[:-2] >= 0) & (ds[2:] >= 0)  # a lone stamp away and back: one damaged
    if jump.any() and 2 * int(fast.sum()) <= fast.size:
        k = int(np.argmax(jump))
        text = (
            f"the stamps jump {ds[k]:.6g} s forward from message {int(idx[k])} while the log "
            f"time advances {dl[k]:.6g} s (more than {RATE_FACTOR:g}× + {LATENESS_S:g} s: a "
            "clock jump?)"
        )
        if on_invalid == "raise":
            fail(k, text + "; --drop-invalid keeps the messages, with a gap there")
        return (
            f"WARNING file {file}, topic {topic}, message {int(idx[k + 1])}, field {field}: "
            f"{text}; kept"
        )
    # the rate over pairs of messages half the topic apart (the median: one damaged stamp
    # or log time moves two pairs only)
    h = n // 2
    span_s = (s[h:] - s[: n - h]) / 1e9
    span_l = (lt[h:] - lt[: n - h]) / 1e9
    ok = span_l > 0
    rate = float(np.median(span_s[ok] / span_l[ok])) if ok.any() else 1.0
    if not 1 / RATE_FACTOR <= rate <= RATE_FACTOR:
        word = "faster" if rate > 1 else "slower"
        factor = rate if rate > 1 else 1 / rate
        return (
            f"WARNING file {file}, topic {topic}, field {field}: the stamps advance "
            f"{factor:.3g}× {word} than the log's record times (a simulator not at real "
            "time, or a re-recorded replay?); read as they are"
        )
    return None
