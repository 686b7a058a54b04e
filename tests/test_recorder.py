"""The tick recorder: ring semantics, the sequence lock, dumps, and a reader in another process."""

from __future__ import annotations

import json
import subprocess
import time
import sys

import numpy as np
import pytest

from medportd.rt.recorder import (FIELDS, RECORD_SIZE, Field, FlightDump, Recorder,
                                  RecorderFormatError, read_records)

from conftest import REPO

PERIOD = 4_000_000


def _write(recorder, ticks):
    for tick in ticks:
        recorder.clear_scratch()
        recorder.scratch_i[Field.tick] = tick
        recorder.scratch_i[Field.scheduled_ns] = tick * PERIOD
        recorder.scratch_i[Field.wake_ns] = tick * PERIOD + 50_000
        recorder.scratch_f[Field.q_setpoint_rad:Field.q_setpoint_rad + 6] = tick * 0.001
        recorder.commit()


def test_every_record_field_is_eight_bytes_and_documented():
    from medportd.rt import recorder
    assert RECORD_SIZE == 8 * sum(count for _, _, count in FIELDS)
    for name, _, _ in FIELDS:
        assert f"| {name}" in recorder.__doc__ or f", {name}" in recorder.__doc__, name


def test_ring_keeps_the_newest_records_in_order(tmp_path):
    rec = Recorder(tmp_path / "r.bin", 100, PERIOD)
    _write(rec, range(250))
    header, records = read_records(tmp_path / "r.bin")
    assert header.written == 250 and header.capacity == 100 and header.period_ns == PERIOD
    assert records["tick"].tolist() == list(range(150, 250))
    assert records["q_setpoint_rad"][0, 5] == pytest.approx(0.150)
    assert np.isnan(records["est_position_m"]).all()   # never written: unknown
    assert (records["qtm_age_ns"] == -1).all() and (records["phase"] == -1).all()


def test_a_record_being_written_is_left_out(tmp_path):
    rec = Recorder(tmp_path / "r.bin", 10, PERIOD)
    _write(rec, range(5))
    rec._ring[3, 0] = 2 * 3 + 1          # the writer is in the middle of record 3
    _, records = read_records(tmp_path / "r.bin")
    assert records["tick"].tolist() == [0, 1, 2, 4]


def test_dump_holds_the_last_records_in_the_same_format(tmp_path):
    rec = Recorder(tmp_path / "r.bin", 100, PERIOD)
    _write(rec, range(180))
    rec.dump(tmp_path / "d.bin", 25)
    header, records = read_records(tmp_path / "d.bin")
    assert header.written == 25 and records["tick"].tolist() == list(range(155, 180))


def test_incremental_dump_is_bounded_per_step_and_unaffected_by_new_ticks(tmp_path):
    rec = Recorder(tmp_path / "r.bin", 100, PERIOD)
    _write(rec, range(60))
    dump = FlightDump(rec, tmp_path / "d.bin", 40)
    steps = 0
    while not dump.step(max_records=7):
        _write(rec, [1000 + steps])      # the loop keeps ticking meanwhile
        steps += 1
    assert steps == 5
    _, records = read_records(tmp_path / "d.bin")
    assert records["tick"].tolist() == list(range(20, 60))


def test_garbage_file_is_refused(tmp_path):
    path = tmp_path / "x.bin"
    path.write_bytes(b"nope" * 2000)
    with pytest.raises(RecorderFormatError):
        read_records(path)


def test_another_process_reads_while_the_writer_runs(tmp_path):
    path = tmp_path / "r.bin"
    rec = Recorder(path, 5000, PERIOD)
    _write(rec, range(100))
    reader = subprocess.Popen(
        [sys.executable, "-c",
         "import json,sys\nfrom medportd.rt.recorder import read_records\n"
         "out=[]\nfor _ in range(200):\n"
         "    h,r=read_records(sys.argv[1]); t=r['tick']\n"
         "    out.append([int(len(t)), bool(((t[1:]-t[:-1])==1).all()),"
         " bool((r['wake_ns']-r['scheduled_ns']==50000).all())])\n"
         "print(json.dumps(out))", str(path)],
        cwd=REPO, stdout=subprocess.PIPE, text=True)
    tick = 100
    while reader.poll() is None:      # ~10,000 records/s: the ring laps in 0.5 s, not during a read
        _write(rec, range(tick, tick + 10))
        tick += 10
        time.sleep(0.001)
    results = json.loads(reader.stdout.read())
    assert all(contiguous and consistent for _, contiguous, consistent in results)
    assert all(n >= 100 for n, _, _ in results)
