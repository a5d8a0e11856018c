"""Streamed runs (runner.stream): the same samples, hops, falls and bag as the whole run,
in memory that does not grow with the duration; falls and the one metrics table in
``hopper run`` and ``hopper analyze``."""
import json
import tracemalloc

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from hopper_sim.analysis import report
from hopper_sim.app import cli
from hopper_sim.run import metrics, runner
from hopper_sim.run.rundata import TICK_FIELDS
from hopper_sim.run.scenario import load


def _short(name: str, duration: float, sets: dict | None = None):
    sc = load(name, sets)
    sc.duration = duration
    sc.schedule = [e for e in sc.schedule if e.t <= duration]
    return sc


@pytest.fixture(scope="module")
def fig10():
    sc = _short("fig10", 6.0)
    return sc, runner.run(sc)


@pytest.mark.parametrize("chunk", [1, 997, 2500, 10_000])
def test_chunks_join_to_the_same_samples(fig10, chunk):
    sc, whole = fig10
    chunks = list(runner.stream(sc, chunk_ticks=chunk))
    assert [c.n for c in chunks[:-1]] == [chunk] * (len(chunks) - 1)
    joined = runner.join(chunks)
    for name in TICK_FIELDS:
        a, b = getattr(whole, name), getattr(joined, name)
        assert (a is None) == (b is None), name
        if a is not None:
            assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert joined.setpoints == whole.setpoints and joined.sim_events == whole.sim_events
    # each chunk's setpoints lie in its span, its events in the steps it took (to the
    # next chunk's first sample)
    dt = sc.sim.integrator.dt
    for c in chunks:
        assert all(c.t[0] <= t <= c.t[-1] for t, *_ in c.setpoints)
        assert all(c.t[0] <= t <= c.t[-1] + dt for t, _ in c.sim_events)


def test_open_loop_streams_too():
    sc = _short("fig2", 2.0)
    whole = runner.run(sc, open_loop=True)
    joined = runner.join(list(runner.stream(sc, open_loop=True, chunk_ticks=300)))
    assert not joined.has_controller
    assert all(np.array_equal(getattr(whole, n), getattr(joined, n)) for n in TICK_FIELDS
               if getattr(whole, n) is not None)


@pytest.mark.parametrize("chunk", [1, 450, 3000])
def test_hop_counter_in_chunks_gives_the_batch_hops(fig10, chunk):
    _, r = fig10
    batch = r.hops()
    assert len(batch) >= 4
    counter = metrics.HopCounter()
    for s in range(0, r.n, chunk):
        sl = slice(s, s + chunk)
        counter.feed(r.t[sl], r.contact[sl], r.hip_y[sl], r.y0[sl], r.dx2[sl], r.theta2[sl])
    # bit for bit: the open hop keeps its samples, so its means are the whole hop's sums
    assert counter.hops == batch
    # the hop from its definition: stance between the edges, apex in the flight
    h, i0 = batch[1], int(np.searchsorted(r.t, batch[1].t_touchdown))
    i1, i2 = (int(np.searchsorted(r.t, x)) for x in (h.t_liftoff, h.t_next_touchdown))
    assert r.contact[i0:i1].all() and not r.contact[i1:i2].any()
    assert h.apex_hip == r.hip_y[i1:i2].max()


def test_tally_fall_is_the_whole_runs_fall():
    sc = _short("fig6", 6.0, {"control.K1": 0.05})
    whole = runner.run(sc)
    expected = whole.fall()
    assert expected is not None
    for chunk in (1000, expected.index, expected.index + 1):   # the fall at a chunk's start
        tally = runner.Tally()
        for c in runner.stream(sc, chunk_ticks=chunk):
            tally.feed(c)
        assert tally.fall == expected
        assert tally.last_good == runner.sample(whole, expected.index - 1)
        assert tally.hops == whole.hops()
        assert tally.n == whole.n and tally.t_last == whole.t[-1]


def test_streamed_bag_is_the_whole_runs_bag(tmp_path, capsys):
    sc = _short("fig10", 12.0)     # two bag chunks, setpoints in the first
    runner.write_bag(runner.run(sc), tmp_path / "whole")
    assert cli.main(["run", "fig10", "--duration", "12", "--bag", str(tmp_path / "streamed"),
                     "--quiet"]) == 0

    def messages(path):
        with Reader(path) as r:
            return [(c.topic, t, bytes(d)) for c, t, d in r.messages()]
    assert messages(tmp_path / "streamed") == messages(tmp_path / "whole")


def test_a_diverged_runs_bag_holds_it_to_its_last_good_sample(tmp_path, capsys):
    # an energy bound below Fig. 5's 2 m hopping (diverges at t = 15.085 s, in the
    # second bag chunk): the bag is the run to its last good sample, not to the last
    # whole chunk
    sets = {"integrator.max_energy": 230.0}
    assert cli.main(["run", "fig5", "--duration", "20", "--set", "integrator.max_energy=230",
                     "--bag", str(tmp_path / "diverged"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "diverged at t = 15.085" in err and "holds the run until then" in err
    upto = _short("fig5", 15.085, sets)      # samples 0 .. 15.084 s
    runner.write_bag(runner.run(upto), tmp_path / "upto")

    def messages(path):
        with Reader(path) as r:
            return [(c.topic, t, bytes(d)) for c, t, d in r.messages()]
    got = messages(tmp_path / "diverged")
    assert max(t for _, t, _ in got) == 15_084_000_000
    assert got == messages(tmp_path / "upto")


def _peak(duration: float) -> int:
    sc = _short("fig10", duration)
    tracemalloc.start()
    tally = runner.Tally()
    for c in runner.stream(sc, chunk_ticks=2000):
        tally.feed(c)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def test_memory_is_bounded_by_the_chunk_not_the_duration():
    """Four times the run, the same peak of allocations: one chunk's arrays (2000 ticks,
    ~0.5 MB) and per-hop records (one hop per second, ~1 kB), not 240 bytes per tick."""
    short, long = _peak(6.0), _peak(24.0)
    per_tick = 18_000 * 240     # what the extra 18 s would hold as whole arrays
    assert long - short < 0.1 * per_tick, (short, long)


def test_run_prints_the_fall(capsys):
    assert cli.main(["run", "fig6", "--set", "control.K1=0.05"]) == 0
    out = capsys.readouterr().out
    sc = load("fig6", {"control.K1": 0.05})
    fall = runner.run(sc).fall()
    line = next(ln for ln in out.splitlines() if ln.startswith("FELL"))
    assert f"t = {fall.t:.3f} s" in line and f"last good state at t = {fall.last_good_t:.3f}" \
        in line
    assert ("hip at" if fall.cause == "hip" else "|theta2|") in line


def test_analyze_reports_the_fall_and_prints_the_run_table(tmp_path, capsys):
    bag = tmp_path / "fig6"
    assert cli.main(["run", "fig6", "--set", "control.K1=0.05", "--bag", str(bag)]) == 0
    run_out = capsys.readouterr().out
    assert cli.main(["analyze", str(bag), "--figures", "vertical", "--params", "fig6"]) == 0
    ana_out = capsys.readouterr().out
    # the one table: from "N hops" through the fall line, the same text in both
    def table(text):
        lines = text.splitlines()
        start = next(i for i, ln in enumerate(lines) if " hops" in ln and ln[0].isdigit())
        end = next(i for i, ln in enumerate(lines) if ln.startswith("FELL"))
        return lines[start:end + 1]
    assert table(run_out) == table(ana_out)
    doc = json.loads((tmp_path / "fig6_analysis" / "metrics.json").read_text())
    fall = runner.run(load("fig6", {"control.K1": 0.05})).fall()
    assert doc["fall"]["cause"] == fall.cause
    assert doc["fall"]["t"] == pytest.approx(fall.t, abs=1e-9)
    assert doc["fall"]["last_good_state"]["t"] == pytest.approx(fall.last_good_t, abs=1e-9)
    page = (tmp_path / "fig6_analysis" / "index.html").read_text()
    assert f"FELL at t = {fall.t:.3f} s" in page


def test_a_run_that_stands_reports_no_fall(fig10, tmp_path):
    _, r = fig10
    rep = report.build(r)
    assert rep.fall is None and rep.as_dict()["fall"] is None
    assert "FELL" not in report.format_table(rep)
