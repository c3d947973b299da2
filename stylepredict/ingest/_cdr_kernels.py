"""numba kernel of the batch ``TrackedAgentArray`` decoder (imported lazily: numba is slow to load).

One call walks many little-endian CDR payloads laid end to end in one ``uint8`` buffer and
writes every agent's fields straight into column arrays: no Python object per agent. The
layout and the alignment rules are those of ``cdr.FastTrackedAgentArray.decode_into`` (the
per-message reference decoder): XCDR1 plain CDR, every primitive aligned to its size relative
to the end of the 4-byte encapsulation header, strings as a uint32 length that counts the
terminating NUL, then the bytes.

Each payload must start at a buffer offset ≡ 4 (mod 8), so that every 8-aligned CDR double
is 8-aligned in the buffer and can be read through a ``float64`` view of it (``cdr`` builds
the buffer that way).
"""

from __future__ import annotations

import numpy as np

from stylepredict._numba import njit

# error codes returned in ``status[1]`` (the field that did not fit); 0 means success
ERR_FIELDS = (
    "",
    "header.stamp",
    "header.frame_id",
    "episode_id",
    "agents",
    "id",
    "x",
    "lane",
    "agent_type",
    "label",
)
AGENT_MIN_BYTES = 60  # [bytes] the smallest CDR TrackedAgent (three empty strings, padding)


@njit(cache=True, nogil=True)
def _u32(buf: np.ndarray, pos: int) -> int:
    return int(
        np.int64(buf[pos])
        | (np.int64(buf[pos + 1]) << 8)
        | (np.int64(buf[pos + 2]) << 16)
        | (np.int64(buf[pos + 3]) << 24)
    )


@njit(cache=True, nogil=True)
def _align(pos: int, start: int, size: int) -> int:
    # ``pos + (-rel) % size`` for the power-of-two sizes of CDR (a mask, not a division)
    rel = pos - start - 4
    return pos + ((-rel) & (size - 1))


@njit(cache=True, nogil=True)
def decode_tracked_agent_arrays(
    buf: np.ndarray,
    f64: np.ndarray,
    starts: np.ndarray,
    lengths: np.ndarray,
    n_agents: np.ndarray,
    stamps: np.ndarray,
    meta_spans: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    vx: np.ndarray,
    vy: np.ndarray,
    lane: np.ndarray,
    id_spans: np.ndarray,
    type_spans: np.ndarray,
    status: np.ndarray,
) -> int:
    """Decode every payload ``buf[starts[m] : starts[m] + lengths[m]]``.

    Args:
        buf: the payloads end to end (uint8), each starting at an offset ≡ 4 (mod 8).
        f64: ``buf`` viewed as float64 (same memory).
        starts, lengths: each payload's offset and length in ``buf``.
        n_agents, stamps: out, per message: the number of agents and the header stamp [ns].
        meta_spans: out, per message: (frame_id start, length, episode_id start, length).
        x, y, vx, vy, lane: out, per agent (sized for the largest possible count).
        id_spans, type_spans: out, per agent: (start, length) of the string in ``buf``.
        status: out: (message index, error code, agent index) of the first payload that does
            not fit; error code 0 when all fit.

    Returns:
        The number of agents written.
    """
    k = 0
    for m in range(starts.shape[0]):
        start = starts[m]
        end = start + lengths[m]
        pos = start + 4
        status[0] = m
        status[2] = -1
        # header.stamp: int32 sec, uint32 nanosec
        if pos + 8 > end:
            status[1] = 1
            return k
        sec = _u32(buf, pos)
        if sec >= 2147483648:
            sec -= 4294967296
        nsec = _u32(buf, pos + 4)
        stamps[m] = sec * 1_000_000_000 + nsec
        pos += 8
        # header.frame_id, episode_id
        for j in range(2):
            if pos + 4 > end:
                status[1] = 2 + j
                return k
            n = _u32(buf, pos)
            if pos + 4 + n > end:
                status[1] = 2 + j
                return k
            meta_spans[m, 2 * j] = pos + 4
            meta_spans[m, 2 * j + 1] = max(n - 1, 0)
            pos = _align(pos + 4 + n, start, 4)
        # agents
        if pos + 4 > end:
            status[1] = 4
            return k
        count = _u32(buf, pos)
        pos += 4
        if count * 60 > end - pos:
            status[1] = 4
            return k
        n_agents[m] = count
        for a in range(count):
            status[2] = a
            # id
            if pos + 4 > end:
                status[1] = 5
                return k
            n = _u32(buf, pos)
            if pos + 4 + n > end:
                status[1] = 5
                return k
            id_spans[k, 0] = pos + 4
            id_spans[k, 1] = max(n - 1, 0)
            pos = _align(pos + 4 + n, start, 8)
            # x, y, vx, vy, heading
            if pos + 40 > end:
                status[1] = 6
                return k
            q = pos // 8
            x[k] = f64[q]
            y[k] = f64[q + 1]
            vx[k] = f64[q + 2]
            vy[k] = f64[q + 3]
            pos += 40
            # lane: int16
            if pos + 2 > end:
                status[1] = 7
                return k
            v = np.int64(buf[pos]) | (np.int64(buf[pos + 1]) << 8)
            if v >= 32768:
                v -= 65536
            lane[k] = v
            pos = _align(pos + 2, start, 4)
            # agent_type, label
            for j in range(2):
                if pos + 4 > end:
                    status[1] = 8 + j
                    return k
                n = _u32(buf, pos)
                if pos + 4 + n > end:
                    status[1] = 8 + j
                    return k
                if j == 0:
                    type_spans[k, 0] = pos + 4
                    type_spans[k, 1] = max(n - 1, 0)
                pos = _align(pos + 4 + n, start, 4)
            k += 1
    status[1] = 0
    return k


@njit(cache=True, nogil=True)
def gather_strings(
    buf: np.ndarray,
    spans: np.ndarray,
    n: int,
    out: np.ndarray,
    offsets: np.ndarray,
    default: np.ndarray,
) -> int:
    """Copy ``n`` strings ``buf[s : s + len]`` end to end into ``out``; Arrow offsets. An
    empty string is replaced by ``default`` (which may itself be empty).

    Returns:
        The number of bytes written.
    """
    o = 0
    offsets[0] = 0
    nd = default.shape[0]
    for i in range(n):
        s = spans[i, 0]
        ln = spans[i, 1]
        if ln == 0:
            for b in range(nd):
                out[o + b] = default[b]
            o += nd
        else:
            for b in range(ln):
                out[o + b] = buf[s + b]
            o += ln
        offsets[i + 1] = o
    return o
