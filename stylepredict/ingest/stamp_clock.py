"""A topic's header stamps against its messages' record times (the container's log times).

An MCAP or bag keeps, besides the header stamp a message carries, the time the recorder
received it (``log_time``). Both clocks measure the same seconds, so between two messages
the stamps advance about as much as the log times do. What may come between the two:

- **clock drift** between the machine that stamps and the one that records: at most 500 ppm
  (the kernel's slew limit under NTP), far inside any tolerance below;
- **a clock that is not wall time**: a simulator running slower or faster than real time
  (stamps in simulated time, log times in wall time) or a replay re-recorded at another
  ``--rate``. :data:`RATE_FACTOR` allows stamps to advance up to 10 times faster or slower;
- **bursty recording**: a message waits in a publisher's, the network's or the recorder's
  queue, so it is recorded later than its successor waited; the log times bunch up and then
  spread. :data:`LATENESS_S` bounds how much later one message may be recorded than the next.

The errors this is for lie far outside that: a stamp set once and never updated (ratio 0),
microseconds or milliseconds written in ``nanosec`` (1000 or 10⁶ times too slow within each
second), milliseconds written as seconds (1000 times too fast), a clock jump of an hour.

:func:`check_stamp_clock` tests, in this order (each on numpy arrays of one value per message):

1. *Steps too slow*: in more than half of the steps between consecutive messages (those whose
   log time advances, if they are at least half of all steps), the stamp advances less than
   ``1 / RATE_FACTOR`` of the log time. A burst cannot do that to most steps: a waiting
   message makes one step long and the following ones short.
2. *Steps too fast*: a step whose stamp advances more than ``RATE_FACTOR`` times its log
   time plus ``LATENESS_S``. In most steps: the stamps run too fast (a unit). In a few, with
   the stamps ascending on both sides: a clock jump. A lone stamp that jumps away and comes
   back is one damaged stamp, left to ``core._check_stamps`` (time goes backwards), as are
   the first and last steps (a damaged first or last stamp is dropped there with a warning).
3. *Rate*: over pairs of messages half the topic apart, the median of how far the stamps'
   advance lies outside ``[log advance / RATE_FACTOR − LATENESS_S, RATE_FACTOR × log
   advance + LATENESS_S]`` (the median: one damaged stamp or log time moves two pairs only).

A topic with fewer than :data:`MIN_MESSAGES` stamped messages, or whose log times do not
advance (all zero, or all one value such as the first stamp), is not tested. Messages whose
header stamp is unset (zero: the log time stands in) are left out.
"""

from __future__ import annotations

import numpy as np

from stylepredict.ingest.errors import StampClockError

#: How much faster or slower than the log times the stamps may advance (a simulator or a
#: replay not at real time); unit errors are factors of 1000.
RATE_FACTOR = 10.0
#: How much later than its successor a message may be recorded [s]: queue backlogs of a
#: loaded tracker or recorder reach seconds; a clock jump of a minute or an hour is beyond.
LATENESS_S = 10.0
#: Fewer stamped messages than this in a topic are not tested (a median needs a few steps).
MIN_MESSAGES = 5


def check_stamp_clock(
    msg_index: np.ndarray,
    stamp_ns: np.ndarray,
    log_time_ns: np.ndarray,
    *,
    file: str,
    topic: str,
    field: str = "header.stamp",
) -> None:
    """Refuse header stamps that do not advance with the messages' log times.

    Args:
        msg_index: per message, its index in the topic (ascending: the log's order).
        stamp_ns: per message, its header stamp [ns] (0: unset, left out).
        log_time_ns: per message, its log (record) time [ns].
        file: the log, for the message.
        topic: the topic, for the message.
        field: the stamp's field path, for the message.

    Raises:
        StampClockError: naming file, topic, the first offending message and the field.
    """
    stamped = stamp_ns != 0
    idx = np.asarray(msg_index)[stamped]
    s = np.asarray(stamp_ns, dtype=np.int64)[stamped]
    lt = np.asarray(log_time_ns, dtype=np.int64)[stamped]
    n = s.size
    if n < MIN_MESSAGES or lt.max() == lt.min():
        return
    ds = np.diff(s) / 1e9  # [s] (differences of int64 first: exact before the float)
    dl = np.diff(lt) / 1e9

    def fail(step: int, text: str) -> None:
        raise StampClockError(
            text, file=file, topic=topic, message_index=int(idx[step + 1]), field=field
        )

    # 1. steps too slow
    advancing = dl > 0
    slow = advancing & (ds < dl / RATE_FACTOR)
    # (where most log times repeat, the recorder wrote in bursts or coarse times: no steps)
    if 2 * int(advancing.sum()) >= ds.size and 2 * int(slow.sum()) > int(advancing.sum()):
        first = int(np.argmax(slow))
        if s.max() == s.min():
            fail(
                first,
                f"the stamps do not advance: all {n} messages carry {s[0] / 1e9:.9f} s while "
                f"their log times span {(lt.max() - lt.min()) / 1e9:.6g} s (a stamp set once "
                "and never updated?)",
            )
        fail(
            first,
            f"the stamps advance too slowly for the log's record times: in {int(slow.sum())} "
            f"of {int(advancing.sum())} steps less than 1/{RATE_FACTOR:g} of the log time "
            f"(median step {np.median(ds[advancing]):.6g} s against "
            f"{np.median(dl[advancing]):.6g} s; microseconds or milliseconds in nanosec?)",
        )
    # 2. steps too fast: a unit (most steps) or a clock jump (a few, ascending around it)
    fast = ds > RATE_FACTOR * np.maximum(dl, 0.0) + LATENESS_S
    if 2 * int(fast.sum()) > fast.size:
        first = int(np.argmax(fast))
        fail(
            first,
            f"the stamps advance too fast for the log's record times: in {int(fast.sum())} "
            f"of {fast.size} steps more than {RATE_FACTOR:g}× the log time + {LATENESS_S:g} s "
            f"(median step {np.median(ds):.6g} s against {np.median(dl):.6g} s; milliseconds "
            "written as seconds?)",
        )
    jump = fast.copy()
    jump[[0, -1]] = False  # the first and last steps: core._check_stamps' edge test
    jump[1:-1] &= (ds[:-2] >= 0) & (ds[2:] >= 0)  # a lone stamp away and back: one damaged
    if jump.any():
        k = int(np.argmax(jump))
        fail(
            k,
            f"the stamps jump {ds[k]:.6g} s forward from message {int(idx[k])} while the log "
            f"time advances {dl[k]:.6g} s (more than {RATE_FACTOR:g}× + {LATENESS_S:g} s: a "
            "clock jump?)",
        )
    # 3. the rate over pairs half the topic apart
    h = n // 2
    span_s = (s[h:] - s[: n - h]) / 1e9
    span_l = np.maximum((lt[h:] - lt[: n - h]) / 1e9, 0.0)
    too_fast = span_s - (RATE_FACTOR * span_l + LATENESS_S)
    too_slow = (span_l / RATE_FACTOR - LATENESS_S) - span_s
    for outside, word in ((too_fast, "fast"), (too_slow, "slowly")):
        if float(np.median(outside)) > 0:
            pair = int(np.argmax(outside > 0))
            fail(
                pair + h - 1,
                f"the stamps advance too {word} for the log's record times: "
                f"{span_s[pair]:.6g} s from message {int(idx[pair])} against "
                f"{span_l[pair]:.6g} s of log time (in most pairs of messages half the topic "
                f"apart, outside {RATE_FACTOR:g}× ± {LATENESS_S:g} s)",
            )
