"""``hopper sweep`` (hopper_sim/run/sweep.py, app/sweep_cli.py, analysis/sweep_plots.py).

Checked here: the spec's format and every way it can be wrong (one clear line,
exit status 2, nothing written); the grid's order, its stable ids and its
laziness; a sweep point is the run of that point (the grid value replaces the
scenario's schedule value too); a small in-process sweep has every point once, a
fall and a divergence as rows that say so, Fig. 6's printed K1 = 0.05 fallen and
0.25 upright; ``--resume`` after a kill mid-line runs only the missing points and
yields the same table; the plots and the index page; the spectral radius column
is the return map's.  The Dask executors: test_sweep_dask.py.
"""
from __future__ import annotations

import csv
import io
import itertools
import math
import tracemalloc
from pathlib import Path

import pytest

from hopper_sim.app import sweep_cli
from hopper_sim.app.cli import main
from hopper_sim.run import metrics, sweep
from hopper_sim.run.scenario import load

#: Fig. 6 (Method 1) at the printed K1 = 0.05 (falls within ~3 hops after gravity is
#: switched on at t = 1 s) and at the scenario's 0.25 (stable: 0.645 a hop); an energy
#: bound of 1 J (the hopper standing holds ~100 J) makes the integrator's blow-up check
#: fire on the first ticks: a diverged point
SPEC_2D = """\
sweep:
  scenario: fig6
  duration: 4.0
  grid:
    control.K1: [0.05, 0.25]
    integrator.max_energy: [1.0, 1.0e+5]
"""


def _write(tmp_path: Path, text: str, name: str = "spec.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _spec(text: str, tmp_path: Path) -> sweep.Spec:
    return sweep.load_spec(_write(tmp_path, text))


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# -- the spec ---------------------------------------------------------------------

def test_spec_lists_and_ranges(tmp_path):
    s = _spec("""\
sweep:
  scenario: fig10
  duration: 20.0
  grid:
    control.K1: [0.1, 0.15, 0.2, 0.25, 0.3]
    control.speed: {start: 0.25, stop: 2.0, num: 8}
""", tmp_path)
    assert s.keys == ["control.K1", "control.speed"]
    assert s.axes[0].values == (0.1, 0.15, 0.2, 0.25, 0.3)
    sp = s.axes[1].values
    # both ends exactly, evenly spaced (0.25 apart)
    assert len(sp) == 8 and sp[0] == 0.25 and sp[-1] == 2.0
    assert all(abs((b - a) - 0.25) < 1e-12 for a, b in zip(sp, sp[1:]))
    assert s.size == 40
    assert s.job.duration == 20.0 and not s.job.stability
    assert Path(s.job.scenario).is_absolute() and Path(s.job.scenario).name == "fig10.yaml"
    # default plots: every plottable metric but the spectral radius (not asked)
    assert "spectral_radius" not in s.metrics and "speed_error" in s.metrics
    assert "spectral_radius" not in s.columns()


def test_spec_scenario_file_beside_the_spec_and_options(tmp_path):
    (tmp_path / "my.yaml").write_text((Path(load("fig6").source)).read_text())
    s = _spec("""\
sweep:
  scenario: my.yaml
  grid: {control.K1: {start: 0.2, stop: 0.2, num: 1}}
  metrics: [spectral_radius, hops]
  stability: true
""", tmp_path)
    assert Path(s.job.scenario) == (tmp_path / "my.yaml").resolve()
    assert s.job.duration is None and s.job.stability
    assert s.axes[0].values == (0.2,)
    assert s.metrics == ("spectral_radius", "hops")
    assert s.columns()[-1] == "spectral_radius"


BAD = {
    # case: (grid or spec body, words the one error line must contain)
    "unknown parameter": ("  grid: {control.K9: [1]}",
                          ["sweep.grid.control.K9", "unknown parameter",
                           "did you mean control.K1, control.K2, control.K3?"]),
    "unknown group": ("  grid: {foo.bar: [1]}", ["foo.bar", "unknown parameter",
                                                 "control.*"]),
    "empty grid": ("  grid: {}", ["sweep.grid", "at least one parameter"]),
    "no grid": ("  duration: 2.0", ["sweep.grid", "at least one parameter"]),
    "empty list": ("  grid: {control.K1: []}", ["sweep.grid.control.K1", "empty"]),
    "refused value": ("  grid: {control.K1: [0.2, -1.0]}",
                      ["sweep.grid.control.K1.1", "-1.0", "must be >= 0"]),
    "refused range": ("  grid: {model.M1: {start: 0.0, stop: 2.0, num: 3}}",
                      ["sweep.grid.model.M1", "0.0", "must be > 0"]),
    "a word for a number": ("  grid: {control.K1: [fast]}", ["control.K1", "'fast'",
                                                            "expected a number"]),
    "YAML 1.1 exponent": ("  grid: {integrator.max_energy: [1.0e5]}",
                          ["integrator.max_energy", "YAML reads 1.0e5 as text"]),
    "an integer parameter": ("  grid: {control.method: [1, 2.5]}",
                             ["control.method", "2.5", "integer"]),
    "a choice": ("  grid: {control.descent: [active, sideways]}",
                 ["control.descent", "sideways"]),
    "range without num": ("  grid: {control.K1: {start: 0.1, stop: 0.3}}",
                          ["control.K1", "missing ['num']"]),
    "range num 0": ("  grid: {control.K1: {start: 0.1, stop: 0.3, num: 0}}",
                    ["control.K1", "num must be a whole number >= 1"]),
    "range of words": ("  grid: {control.K1: {start: a, stop: 0.3, num: 3}}",
                       ["control.K1", "start must be a finite number"]),
    "repeated value": ("  grid: {control.K1: [0.2, 0.2]}", ["control.K1", "twice"]),
    "repeated as int": ("  grid: {control.K1: [1, 1.0]}", ["control.K1", "twice"]),
    "huge range": ("  grid: {control.K1: {start: 0, stop: 1, num: 100000000000}}",
                   ["control.K1", "more than 10000000 points"]),
    "huge grid": ("  grid:\n    control.K1: {start: 0, stop: 1, num: 10000}\n"
                  "    control.K3: {start: 0, stop: 1, num: 10000}",
                  ["sweep.grid", "100000000 points: more than 10000000"]),
    "nested value": ("  grid: {control.K1: [[0.2]]}", ["control.K1", "must be a number"]),
    "a scalar axis": ("  grid: {control.K1: 0.2}", ["control.K1", "expected a list"]),
    "unknown field": ("  grid: {control.K1: [0.2]}\n  gird: 1", ["sweep.gird",
                                                                "unknown field"]),
    "bad duration": ("  grid: {control.K1: [0.2]}\n  duration: -3", ["sweep.duration",
                                                                     "(0, 1e5]"]),
    "bad stability": ("  grid: {control.K1: [0.2]}\n  stability: maybe",
                      ["sweep.stability", "true or false"]),
    "unknown metric": ("  grid: {control.K1: [0.2]}\n  metrics: [speed]",
                       ["sweep.metrics.0", "unknown metric 'speed'"]),
    "radius not asked": ("  grid: {control.K1: [0.2]}\n  metrics: [spectral_radius]",
                         ["spectral_radius needs stability: true"]),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_spec_is_one_clear_line_exit_2_before_anything_runs(case, tmp_path, capsys):
    body, words = BAD[case]
    spec = _write(tmp_path, f"sweep:\n  scenario: fig6\n{body}\n")
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"hopper sweep: {spec}:"), err   # names the file and its line
    for w in words:
        assert w in err, (w, err)
    assert not out.exists()


@pytest.mark.parametrize("text, words", [
    ("sweep:\n  scenario: nosuchfig\n  grid: {control.K1: [0.2]}\n",
     ["sweep.scenario", "nosuchfig", "no such file"]),
    ("sweep:\n  grid: {control.K1: [0.2]}\n", ["sweep.scenario", "needs a scenario"]),
    ("scenario: {}\n", ["expected a mapping with a 'sweep:' section"]),
    ("sweep: [1\n", ["not valid YAML"]),
])
def test_bad_scenario_or_file(text, words, tmp_path, capsys):
    spec = _write(tmp_path, text)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err, (w, err)


def test_missing_spec_file_and_bad_options(tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "none.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert "cannot read the spec" in capsys.readouterr().err
    spec = _write(tmp_path, SPEC_2D)
    for opt in (["--workers", "0"], ["--chunk", "0"]):
        assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), *opt]) == 2
        assert opt[0] in capsys.readouterr().err
    # a scheduler address that cannot be reached: said, and DIR left untouched
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"),
                 "--scheduler", "nosuchscheme://127.0.0.1:1"]) == 2
    assert "cannot reach a Dask scheduler at nosuchscheme://" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# -- the grid ---------------------------------------------------------------------

def test_grid_order_ids_and_point_scenarios(tmp_path):
    s = _spec("sweep:\n  scenario: fig10\n  duration: 5.0\n  grid:\n"
              "    control.K1: [0.1, 0.2]\n    control.speed: [0.5, 1.0, 1.5]\n", tmp_path)
    pts = list(sweep.grid(s))
    # row-major, last axis fastest; every combination once
    assert [p.index for p in pts] == list(range(6))
    assert [p.params for p in pts] == [
        (("control.K1", a), ("control.speed", b))
        for a, b in itertools.product((0.1, 0.2), (0.5, 1.0, 1.5))]
    assert len({p.id for p in pts}) == 6
    # stable: the same in another expansion, and of the values alone (not of the
    # order of the axes in the spec)
    assert [p.id for p in sweep.grid(s)] == [p.id for p in pts]
    s2 = _spec("sweep:\n  scenario: fig10\n  grid:\n"
               "    control.speed: [1.0]\n    control.K1: [0.2]\n", tmp_path)
    (q,) = sweep.grid(s2)
    assert q.id == next(p.id for p in pts if p.overrides() == {"control.K1": 0.2,
                                                               "control.speed": 1.0})
    # the point's scenario: K1 set; the grid speed replaces the schedule's 0.75 at
    # t = 1 s (the time kept); duration 5 s
    sc = sweep.point_scenario(s.job, pts[5])
    assert sc.control.K1 == 0.2
    assert [(e.t, e.changes) for e in sc.schedule] == [(1.0, {"control.speed": 1.5})]
    assert sc.duration == 5.0
    # a duration before a schedule entry drops it (fig6: gravity on at t = 1 s)
    job = sweep.Job(load("fig6").source, 0.5, False)
    sc6 = sweep.point_scenario(job, sweep.Point(0, "x", (("control.K1", 0.25),)))
    assert sc6.duration == 0.5 and sc6.schedule == []
    # ... but the final setpoints (the stability analysis's gait) are the whole schedule's
    whole = sweep.point_scenario(job, sweep.Point(0, "x", (("control.K1", 0.25),)), True)
    assert [e.changes for e in whole.schedule] == [{"model.g": 9.81}]


@pytest.mark.parametrize("name, params", [
    ("fig10", {"control.K1": 0.15, "control.speed": 1.25}),
    ("fig10", {"integrator.substeps": 4, "model.M2": 12.0, "control.method": 3}),
    ("fig5", {"control.K1": 0.3, "model.K_L": 1200.0}),
    ("fig5", {"model.k0": 0.9, "control.height": 0.3}),       # hip_height entries
    ("fig6", {"control.K1": 0.05, "model.g": 9.0}),
])
def test_point_scenario_is_the_scenario_loaded_with_the_point(name, params):
    """A point's scenario (derived from the file loaded once) is exactly
    ``load(scenario, params)`` (what ``hopper run --set`` runs), with the grid values
    also in the schedule entries that set them."""
    job = sweep.Job(load(name).source, None, False)
    got = sweep.point_scenario(job, sweep.Point(0, "x", tuple(params.items())))
    want = load(name, params)
    for e in want.schedule:
        e.changes.update({k: v for k, v in params.items() if k in e.changes})
    assert got == want
    # the cached file is not changed by a point
    assert sweep.point_scenario(job, sweep.Point(1, "y", ())) == load(name)


def test_grid_is_lazy_for_a_million_points(tmp_path):
    s = _spec("sweep:\n  scenario: fig6\n  grid:\n"
              "    control.K1: {start: 0.0, stop: 1.0, num: 1000}\n"
              "    control.K3: {start: 0.0, stop: 1.0, num: 1000}\n", tmp_path)
    assert s.size == 10 ** 6
    tracemalloc.start()
    try:
        first = list(itertools.islice(sweep.pending(s, set()), 10))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert [p.index for p in first] == list(range(10))
    # a million Points would be hundreds of MB; ten take a few kB
    assert peak < 1_000_000, peak


def test_point_row_counts_only_the_hops_before_a_fall():
    def hop(t0, speed):
        return metrics.Hop(t0, t0 + 0.2, t0 + 0.6, 0.2, 0.4, 1.4, 0.41, speed, speed,
                           0.0, 0.05 + t0 / 100)
    hops = [hop(t, 1.0 if t < 4 else 5.0) for t in (1.0, 2.0, 3.0, 4.0, 5.0)]
    setpoints = [(0.0, "speed", 0.0), (0.0, "height", 0.4), (1.0, "speed", 1.0)]
    fall = metrics.Fall(4.5, "theta2", 4500, 1.3, 0.8, 4.499)
    p = sweep.Point(3, "abc", (("control.K1", 0.2),))
    row = sweep.point_row(p, hops, fall, setpoints, 10.0, None)
    assert row["status"] == "fell" and row["fell"] and row["t_fall"] == 4.5
    assert row["fall_cause"] == "theta2" and "fell at t = 4.500 s" in row["detail"]
    # hops ending before the fall: three; the settled ones (second half of the final
    # speed plateau, t = 1 .. 4.5): from t = 2.75 on, one hop at t = 3
    assert row["hops"] == 3
    assert row["speed_setpoint"] == 1.0 and row["speed_error"] == 0.0
    assert row["mean_speed"] == 1.0
    assert abs(row["apex_height_error"] - 0.01) < 1e-12
    assert row["max_abs_theta2"] == 0.08
    # upright, ending at t = 6: all five hops; settled from t = 3.5: the two at 5 m/s
    up = sweep.point_row(p, hops, None, setpoints, 6.0, None)
    assert up["status"] == "ok" and not up["fell"] and up["hops"] == 5
    assert up["t_fall"] is None and up["detail"] == ""
    assert up["speed_error"] == 4.0 and up["max_abs_theta2"] == 0.1
    # no settled hop at all (the run ends before the plateau's second half has one)
    short = sweep.point_row(p, hops[:1], None, setpoints, 10.0, None)
    assert short["hops"] == 1 and math.isnan(short["speed_error"])
    assert math.isnan(short["max_abs_theta2"])


# -- a small sweep in this process ------------------------------------------------------

@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    spec = _write(d, SPEC_2D)
    out = d / "out"
    rc = main(["sweep", str(spec), "--out", str(out)])
    return spec, out, rc


def test_local_sweep_table(local_sweep):
    spec, out, rc = local_sweep
    assert rc == 0
    rows = _rows(out / "results.csv")
    s = sweep.load_spec(spec)
    assert [r["point_id"] for r in sorted(rows, key=lambda r: int(r["index"]))] == \
        [p.id for p in sweep.grid(s)]
    by = {(float(r["control.K1"]), float(r["integrator.max_energy"])): r for r in rows}
    assert len(by) == 4
    printed, fig6 = by[(0.05, 1.0e5)], by[(0.25, 1.0e5)]
    # the printed gain falls (after gravity comes on at t = 1 s); 0.25 stays up
    assert printed["status"] == "fell" and printed["fell"] == "True"
    assert 1.0 < float(printed["t_fall"]) < 4.0 and printed["fall_cause"] in ("theta2", "hip")
    assert fig6["status"] == "ok" and fig6["fell"] == "False" and fig6["t_fall"] == ""
    assert int(fig6["hops"]) >= 2
    # hopping in place at 0.4 m: the height within 5 cm, the body within 0.3 rad
    assert abs(float(fig6["apex_height_error"])) < 0.05
    assert float(fig6["max_abs_theta2"]) < 0.3
    for k1 in (0.05, 0.25):
        r = by[(k1, 1.0)]
        assert r["status"] == "diverged" and "energy" in r["detail"]
        assert r["hops"] == "0" and r["speed_error"] == "nan"
    assert (out / "spec.yaml").read_text() == spec.read_text()


def test_local_sweep_plots_and_index(local_sweep):
    spec, out, _ = local_sweep
    s = sweep.load_spec(spec)
    page = (out / "index.html").read_text()
    assert "4 of 4 points" in page and "1 ok, 1 fell, 2 diverged, 0 error" in page
    for m in s.metrics:
        png = out / f"{m}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", m
        assert f'src="{m}.png"' in page
    assert 'href="results.csv"' in page


def test_progress_bar_quiet_when_piped(tmp_path, capsys):
    spec = _write(tmp_path, "sweep:\n  scenario: fig6\n  duration: 0.5\n"
                            "  grid: {control.K1: [0.2, 0.3]}\n")
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o")]) == 0
    cap = capsys.readouterr()
    assert "%|" not in cap.err and "pt/s" not in cap.err, cap.err   # no tqdm bar
    assert "2 points in" in cap.out and "2 ok" in cap.out
    # 1-D grid: line plots
    assert (tmp_path / "o" / "speed_error.png").exists()


def test_the_engine_is_prepared_before_the_sweep_is_timed(tmp_path, monkeypatch, capsys):
    # a first run in a checkout compiles the engine for minutes: that is done (and said)
    # before the first chunk, so the chunk sizer, the ETA and the rate see the sweep only
    from hopper_sim.run import batch
    calls = []
    warm, evaluate = batch.warm_up, sweep.evaluate_chunk_timed
    monkeypatch.setattr(batch, "warm_up", lambda *a, **k: calls.append("warm") or warm(*a, **k))
    monkeypatch.setattr(sweep, "evaluate_chunk_timed",
                        lambda *a: calls.append("chunk") or evaluate(*a))
    spec = _write(tmp_path, "sweep:\n  scenario: fig6\n  duration: 0.5\n"
                            "  grid: {control.K1: [0.2, 0.3]}\n")
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o")]) == 0
    assert calls[0] == "warm" and calls.count("warm") == 1 and "chunk" in calls
    out = capsys.readouterr().out
    assert out.index("preparing the batch engine here") < out.index("... ready in") \
        < out.index("2 points in")
    # nothing left to run (--resume of a complete table): nothing to prepare
    calls.clear()
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--resume"]) == 0
    assert calls == [] and "preparing" not in capsys.readouterr().out


def test_resume_runs_only_the_missing_points_and_gives_the_same_table(local_sweep, tmp_path,
                                                                      monkeypatch, capsys):
    spec, full, _ = local_sweep
    table = (full / "results.csv").read_text()
    lines = table.splitlines(keepends=True)
    out = tmp_path / "partial"
    out.mkdir()
    (out / "spec.yaml").write_text(spec.read_text())
    # killed while writing the fourth line: header, two rows, half a row
    (out / "results.csv").write_text("".join(lines[:3]) + lines[3][:len(lines[3]) // 2])
    ran: list[str] = []
    real = sweep.evaluate_chunk

    def counting(job, points):
        ran.extend(p.id for p in points)
        return real(job, points)
    monkeypatch.setattr(sweep, "evaluate_chunk", counting)
    assert main(["sweep", str(spec), "--out", str(out), "--resume"]) == 0
    missing = {r["point_id"] for r in csv.DictReader(io.StringIO("".join(lines[:1] + lines[3:])))}
    assert sorted(ran) == sorted(missing)
    resumed = (out / "results.csv").read_text()
    # the same rows (in completion order: compare as sets), each once
    assert resumed.splitlines()[0] == lines[0].rstrip("\n")
    assert sorted(resumed.splitlines()) == sorted(table.splitlines())
    # a complete table: nothing left to run
    ran.clear()
    assert main(["sweep", str(spec), "--out", str(out), "--resume"]) == 0
    assert ran == []
    assert "4 already in" in capsys.readouterr().out


def test_resume_refuses_another_spec_and_fresh_run_refuses_a_table(local_sweep, tmp_path,
                                                                   capsys):
    spec, full, _ = local_sweep
    other = _write(tmp_path, SPEC_2D.replace("0.25]", "0.3]"), "other.yaml")
    assert main(["sweep", str(other), "--out", str(full), "--resume"]) == 2
    assert "made by another spec" in capsys.readouterr().err
    assert main(["sweep", str(spec), "--out", str(full)]) == 2
    assert "exists: pass --resume" in capsys.readouterr().err


def test_spectral_radius_column_is_the_return_maps(tmp_path):
    s = _spec("sweep:\n  scenario: fig6\n  duration: 0.5\n  stability: true\n"
              "  grid: {control.K1: [0.25]}\n", tmp_path)
    (row,) = sweep.evaluate_chunk(s.job, list(sweep.grid(s)))
    # hopper stability fig6 (K1 = 0.25, K2 = 0.3, K3 = 0.1): 0.645 a hop (README
    # "Stability"); the same map and fixed point, Newton converged to < 1e-7
    assert abs(row["spectral_radius"] - 0.645) < 0.005, row


def test_three_axes_no_plots_and_the_page_says_so(tmp_path, capsys):
    spec = _write(tmp_path, "sweep:\n  scenario: fig6\n  duration: 0.2\n  grid:\n"
                            "    control.K1: [0.2]\n    control.K2: [0.3]\n"
                            "    control.K3: [0.1, 0.2]\n")
    out = tmp_path / "o"
    assert main(["sweep", str(spec), "--out", str(out)]) == 0
    assert not list(out.glob("*.png"))
    page = (out / "index.html").read_text()
    assert "No plots: a 3-D grid" in page and "2 of 2 points" in page
    assert len(_rows(out / "results.csv")) == 2


def _chunk_sizes(sizer, n: int, per_point: float) -> list[int]:
    """The chunks a sizer cuts from n points that each take per_point seconds."""
    sizes = []
    for chunk in sweep_cli.chunks(iter(range(n)), sizer):
        sizes.append(len(chunk))
        sizer.record(len(chunk), per_point * len(chunk))
    return sizes


def test_in_process_chunks_hold_a_seconds_work_to_the_end():
    # one process runs its chunks in turn, each on every core: the tail of the sweep
    # must not shrink to chunks of one or two points (a core idle in each)
    sizes = _chunk_sizes(sweep_cli.ChunkSizer(None, 100), 100, 0.025)
    per_chunk = round(sweep_cli.TARGET_CHUNK_S / 0.025)        # 40 points in 1 s
    full, rest = divmod(100 - sweep_cli.FIRST_CHUNK, per_chunk)
    assert sizes == [sweep_cli.FIRST_CHUNK] + [per_chunk] * full + [rest]   # 1, 40, 40, 19


def test_dask_chunks_leave_every_thread_several():
    sizer = sweep_cli.ChunkSizer(None, 400)
    sizer.threads = 2
    sizes = _chunk_sizes(sizer, 400, 0.025)
    assert sum(sizes) == 400 and max(sizes) <= 40
    # Dask's load balance: however cheap the points, at least CHUNKS_PER_THREAD chunks
    # per worker thread
    assert len(sizes) >= sweep_cli.CHUNKS_PER_THREAD * 2
    cap = 400 // (sweep_cli.CHUNKS_PER_THREAD * 2)
    assert max(sizes) <= cap
    # and of one size to the end (the first, before any point was timed, and the last
    # excepted): the batch engine steps a chunk's points together, and chunks shrunk to
    # one or two points at the end ran at half its rate
    timed = sizes[sweep_cli.FIRST_CHUNK:-1]
    assert timed and set(timed) == {min(cap, round(sweep_cli.TARGET_CHUNK_S / 0.025))}, sizes

    # cheap points, a small sweep: the cap is the whole sweep's, not what is left of it
    sizer = sweep_cli.ChunkSizer(None, 40)
    sizer.threads = 1
    sizes = _chunk_sizes(sizer, 40, 0.001)
    assert sum(sizes) == 40 and sizes[1:] == [10, 10, 10, 9], sizes
