"""The nightly flow's intake: only complete logs, each taken by exactly one worker.

A real writer process appends to a CSV while the test looks; real worker processes race for
the same claims; the outcome is checked on disk.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from reliability.helpers import road_tracks, tracks_csv
from stylepredict.claims import (
    CLAIMS_DIR,
    ClaimError,
    claim,
    claim_status,
    finish,
    is_complete,
    ready_logs,
)

#: Quiet period used by these tests [s] (the flow's default is 60 s).
SETTLE_S = 0.6

SLOW_COPY = textwrap.dedent(
    """
    import sys, time
    src, dst = sys.argv[1], sys.argv[2]
    data = open(src, "rb").read()
    step = max(1, len(data) // 20)
    with open(dst, "wb") as fh:
        for i in range(0, len(data), step):
            fh.write(data[i : i + step]); fh.flush(); time.sleep(0.05)
    """
)


def test_csv_being_copied_is_not_ready_until_it_settles(tmp_path: Path) -> None:
    src = tracks_csv(tmp_path / "src.csv", road_tracks(n_frames=300, n_agents=6))
    incoming = tmp_path / "incoming"
    incoming.mkdir()
    dst = incoming / "drive.csv"
    copier = subprocess.Popen([sys.executable, "-c", SLOW_COPY, str(src), str(dst)])
    seen_partial = 0
    try:
        while copier.poll() is None:
            if dst.exists() and dst.stat().st_size < src.stat().st_size:
                seen_partial += 1
                assert ready_logs([dst], settle_s=SETTLE_S) == []
            time.sleep(0.02)
    finally:
        copier.wait(timeout=30)
    assert seen_partial > 3  # the check really ran while the file grew
    assert ready_logs([dst], settle_s=SETTLE_S) == []  # just finished: not yet settled
    time.sleep(SETTLE_S + 0.1)
    assert ready_logs([dst], settle_s=SETTLE_S, probe_s=0.05) == [dst]
    assert dst.read_bytes() == src.read_bytes()


def test_mcap_footer_and_done_marker(tmp_path: Path) -> None:
    from stylepredict.ingest.writer import write_tracks_mcap

    full = write_tracks_mcap(road_tracks(), tmp_path / "full.mcap")
    half = tmp_path / "half.mcap"
    half.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
    assert is_complete(full, settle_s=3600)  # the footer says so at once
    assert not is_complete(half, settle_s=3600)
    (tmp_path / "half.mcap.done").touch()  # the producer says so
    assert is_complete(half, settle_s=3600)
    hidden = tmp_path / ".drive.csv.Xy12"
    hidden.write_text("x")
    assert ready_logs([hidden, full], settle_s=0) == [full]


def test_ros1_bag_being_recorded_is_not_ready(tmp_path: Path) -> None:
    from rosbags.rosbag1 import Writer

    from reliability.faults import ARRAY, _messages, _store, road_scene

    store = _store(ros1=True)
    path = tmp_path / "rec.bag"
    w = Writer(path)
    w.open()
    conn = w.add_connection("/agents", ARRAY, typestore=store)
    for t, msg in list(_messages(store, road_scene(n_frames=5), ros1=True)):
        w.write(conn, t, store.serialize_ros1(msg, ARRAY))
    assert not is_complete(path, settle_s=0)  # old enough, but the index is not written
    w.close()
    assert is_complete(path, settle_s=0)


def test_fifo_is_never_ready(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.mcap"
    os.mkfifo(fifo)
    assert ready_logs([fifo], settle_s=0) == []


RACER = textwrap.dedent(
    """
    import sys, time
    from stylepredict.claims import claim, finish
    folder, worker, n, start = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
    while time.time() < start:
        pass
    won = []
    for k in range(n):
        key = f"{k:064x}"
        if claim(folder, key, worker=worker, log=f"log{k}"):
            won.append(k)
            finish(folder, key, "done", worker=worker)
    print(",".join(map(str, won)))
    """
)


def test_racing_workers_take_each_log_exactly_once(tmp_path: Path) -> None:
    n_keys, n_workers = 200, 4
    start = time.time() + 1.5  # every worker imports first, then all start together
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", RACER, str(tmp_path), f"w{i}", str(n_keys), str(start)],
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        for i in range(n_workers)
    ]
    won = []
    for p in procs:
        out, _ = p.communicate(timeout=60)
        assert p.returncode == 0
        won.append([int(k) for k in out.strip().split(",") if k])
    taken = [k for w in won for k in w]
    assert sorted(taken) == list(range(n_keys))  # each key once, none lost
    for k in range(n_keys):
        record = claim_status(tmp_path, f"{k:064x}")
        assert record is not None and record["status"] == "done"


def test_claim_rules(tmp_path: Path) -> None:
    key = "ab" * 32
    assert claim(tmp_path, key, worker="a")
    assert claim(tmp_path, key, worker="a")  # the holder again: still its own
    assert not claim(tmp_path, key, worker="b")
    with pytest.raises(ClaimError, match="not claimed by b"):
        finish(tmp_path, key, "done", worker="b")
    # a dead worker's claim is taken over after stale_s
    record = tmp_path / CLAIMS_DIR / f"{key}.json"
    data = json.loads(record.read_text())
    data["time"] -= 100.0
    record.write_text(json.dumps(data))
    assert not claim(tmp_path, key, worker="b", stale_s=1000.0)
    assert claim(tmp_path, key, worker="b", stale_s=10.0)
    finish(tmp_path, key, "failed", worker="b")
    assert not claim(tmp_path, key, worker="c", stale_s=0.0)  # finished content stays taken
    assert claim(tmp_path, "cd" * 32, worker="c")  # new content: a new claim
    with pytest.raises(ClaimError, match="hex digest"):
        claim(tmp_path, "../../etc/passwd", worker="c")


def test_release_gives_back_only_this_workers_unfinished_claim(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from stylepredict import claims

    key = "ab" * 32
    assert claims.claim(tmp_path, key, worker="A")
    assert not claims.release(tmp_path, key, worker="B")  # not B's
    assert claims.claim_status(tmp_path, key)["worker"] == "A"
    assert claims.release(tmp_path, key, worker="A")
    assert claims.claim_status(tmp_path, key) is None
    assert claims.claim(tmp_path, key, worker="A")  # taken again
    claims.finish(tmp_path, key, "done", worker="A")
    assert not claims.release(tmp_path, key, worker="A")  # finished: it stays
    assert claims.claim_status(tmp_path, key)["status"] == "done"

    # B takes A's claim over as stale between A's first read and its delete: B's stays
    other = "cd" * 32
    assert claims.claim(tmp_path, other, worker="A")
    real_read = claims._read
    taken = []

    def read_then_take_over(path: Path) -> dict[str, object] | None:
        held = real_read(path)
        if not taken:
            taken.append(True)
            monkeypatch.setattr(claims, "_read", real_read)
            assert claims.claim(tmp_path, other, worker="B", stale_s=0.0)
        return held

    monkeypatch.setattr(claims, "_read", read_then_take_over)
    assert not claims.release(tmp_path, other, worker="A")
    assert claims.claim_status(tmp_path, other)["worker"] == "B"
    assert not list((tmp_path / claims.CLAIMS_DIR).glob(".*release*"))
