"""The nightly flow's intake (``stylepredict.pipeline.nightly.new_logs``, what ``nightly_flow``
calls first) as two ``serve`` processes on two servers run it: a CSV still being copied is
not taken, and every complete log is taken by exactly one of them."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

from reliability.helpers import road_tracks, tracks_csv
from stylepredict.pipeline.nightly import new_logs

SETTLE_S = 0.6  # [s] unchanged this long: a file without a footer or marker is complete
INTAKE = textwrap.dedent(
    """
    import sys, time
    from stylepredict.pipeline.nightly import new_logs
    folder, root, start = sys.argv[1], sys.argv[2], float(sys.argv[3])
    while time.time() < start:
        pass
    print("\\n".join(p for p, _ in new_logs(folder, root, settle_s=0.0)))
    """
)


def test_a_csv_being_copied_is_not_taken_by_the_intake(tmp_path: Path) -> None:
    src = tracks_csv(tmp_path / "src.csv", road_tracks(n_frames=300, n_agents=6))
    data = src.read_bytes()
    incoming = tmp_path / "incoming"
    incoming.mkdir()
    dst = incoming / "drive.csv"
    with open(dst, "wb") as fh:
        for i in range(0, len(data), len(data) // 8):  # an eighth at a time, as a copy grows
            fh.write(data[i : i + len(data) // 8])
            fh.flush()
            assert new_logs(incoming, tmp_path / "root", settle_s=SETTLE_S) == []
            time.sleep(0.05)
    assert dst.read_bytes() == data
    time.sleep(SETTLE_S + 0.2)
    taken = new_logs(incoming, tmp_path / "root", settle_s=SETTLE_S)
    assert [Path(p).name for p, _ in taken] == ["drive.csv"]


def test_two_intakes_on_two_data_folders_take_each_log_once(tmp_path: Path) -> None:
    from stylepredict.ingest.writer import write_tracks_mcap

    incoming = tmp_path / "incoming"
    incoming.mkdir()
    n_logs = 12
    for k in range(n_logs):  # distinct contents: the claim is keyed by the content hash
        write_tracks_mcap(road_tracks(n_frames=20 + k, episode_id=f"e{k}"), incoming / f"{k}.mcap")
    start = time.time() + 4.0  # both import first, then start together
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", INTAKE, str(incoming), str(tmp_path / f"root{i}"), str(start)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for i in range(2)
    ]
    taken: list[str] = []
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
        taken += [Path(line).name for line in out.splitlines() if line]
    assert sorted(taken) == sorted(f"{k}.mcap" for k in range(n_logs))  # each once, none lost
