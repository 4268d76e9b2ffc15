"""Campaign specs: sampling, checks before anything runs, bad input, the folder's checks,
a chunk run on its own. No cluster."""

from __future__ import annotations

import math
import os
import re
import socket
import subprocess
from pathlib import Path

import dask
import numpy as np
import pytest
import xarray as xr
from campaign_specs import ELTRACK, ROOT, write_spec
from rounding import assert_close
from scipy import stats
from typer.testing import CliRunner

from eltrack.campaign import (
    CampaignError,
    load_campaign,
)
from eltrack.campaign.plan import plan_chunks
from eltrack.cli import app
from eltrack.experiment import run_scenario
from eltrack.metrics import compute_metrics
from eltrack.status import OK

DISTRIBUTIONS = """
[[vary]]
key = "plant.damping_factor"
distribution = "normal"
mean = 1.0
std = 0.1

[[vary]]
key = "controller.gamma_tau"
distribution = "log-uniform"
low = 1e-4
high = 1e-2

[[vary]]
key = "controller.K2"
distribution = "choice"
values = [20.0, 27.0, 35.0]
weights = [1.0, 2.0, 1.0]

[[vary]]
key = "plant.disturbance.sin_amplitude[0]"
distribution = "grid"
values = [0.0, 0.5]

[[vary]]
key = "controller.sigma"
distribution = "grid"
values = [0.2, 0.35, 0.5]
"""


def test_sampled_parameters_follow_their_distributions(tmp_path):
    n = 3000
    campaign = load_campaign(write_spec(tmp_path, runs=n, extra=DISTRIBUTIONS))
    draws = [campaign.parameters(i) for i in range(n)]

    def column(key):
        return np.array([d[key] for d in draws])

    mass = column("plant.mass_factor")
    assert stats.kstest(mass, stats.uniform(0.8, 0.4).cdf).pvalue > 1e-3
    assert mass.min() >= 0.8 and mass.max() < 1.2
    damping = column("plant.damping_factor")
    assert stats.kstest(damping, stats.norm(1.0, 0.1).cdf).pvalue > 1e-3
    # The sample mean and standard deviation within 5 standard errors.
    assert abs(damping.mean() - 1.0) < 5 * 0.1 / math.sqrt(n)
    assert abs(damping.std() - 0.1) < 5 * 0.1 / math.sqrt(2 * n)
    gamma = np.log(column("controller.gamma_tau"))
    assert stats.kstest(gamma, stats.uniform(math.log(1e-4), math.log(100.0)).cdf).pvalue > 1e-3
    seeds = column("controller.rbf.seed")
    assert seeds.dtype.kind == "i" and seeds.min() >= 0 and seeds.max() <= 1000
    assert abs(seeds.mean() - 500.0) < 5 * math.sqrt((1001**2 - 1) / 12 / n)
    k2 = column("controller.K2")
    for value, p in ((20.0, 0.25), (27.0, 0.5), (35.0, 0.25)):
        share = np.mean(k2 == value)
        assert abs(share - p) < 5 * math.sqrt(p * (1 - p) / n), value
    # The grid cycles through its Cartesian product, the first key slowest.
    grid = [(d["plant.disturbance.sin_amplitude[0]"], d["controller.sigma"]) for d in draws[:7]]
    assert grid == [
        (0.0, 0.2),
        (0.0, 0.35),
        (0.0, 0.5),
        (0.5, 0.2),
        (0.5, 0.35),
        (0.5, 0.5),
        (0.0, 0.2),
    ]
    assert campaign.grid_points == 6


def test_a_run_depends_on_the_seed_and_its_index_only(tmp_path):
    small = load_campaign(write_spec(tmp_path, runs=5))
    large = load_campaign(write_spec(tmp_path, runs=500))
    assert [small.parameters(i) for i in range(5)] == [large.parameters(i) for i in range(5)]
    assert large.parameters(499) == large.parameters(499)
    assert small.parameters(0) != small.parameters(1)
    # A list entry becomes an override of the whole list, the other entries kept.
    indexed = load_campaign(
        write_spec(tmp_path, extra=DISTRIBUTIONS.replace("sin_amplitude[0]", "sin_amplitude[2]"))
    )
    sc = indexed.scenario_for(3)
    assert sc.plant.disturbance.sin_amplitude == [0.5, 0.0, 0.5]


BAD_SPECS = [
    ("runs = 12", "runs = 0", "runs"),
    ('distribution = "uniform"', 'distribution = "triangular"', "unknown distribution"),
    ('key = "plant.mass_factor"', 'key = "plant.mas_factor"', "plant.mas_factor"),
    ("low = 0.8", "low = 1.3", "low < high"),
    ('distribution = "integer"', 'distribution = "uniform"', "is an integer"),
    ('scenario = "paper_usv"', 'scenario = "no_such_scenario"', "no_such_scenario"),
    ("seed = 7", "seed = 7\ncolour = 3", "colour: unknown key"),
    ('"simulation.horizon" = 1.0', '"simulation.horizon" = -1.0', "simulation.horizon"),
    (
        '"simulation.horizon" = 1.0',
        '"simulation.horizon" = 1.0\n"plant.mass_factor" = 5.0',
        "set: plant.mass_factor: the campaign varies this key",
    ),
    (
        '[[vary]]\nkey = "controller.rbf.seed"',
        '[[vary]]\nkey = "plant.parameters"\ndistribution = "choice"\n'
        'values = ["cybership2", "nonexistent"]\n\n[[vary]]\nkey = "controller.rbf.seed"',
        "vary[1] (plant.parameters): value 'nonexistent': unknown ship parameter set",
    ),
]


@pytest.mark.parametrize(("old", "new", "message"), BAD_SPECS)
def test_a_malformed_spec_exits_2_naming_the_problem(tmp_path, old, new, message):
    path = write_spec(tmp_path)
    path.write_text(path.read_text().replace(old, new, 1))
    with pytest.raises(CampaignError, match=re.escape(message)):
        load_campaign(path)
    result = CliRunner().invoke(app, ["campaign", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert message in result.output
    assert not (tmp_path / "o").exists()


def test_a_bad_folder_scheduler_or_run_count_exits_2(tmp_path):
    spec = write_spec(tmp_path)
    (tmp_path / "afile").write_text("")
    for out, message in [
        (tmp_path / "afile" / "sub", "afile is not a folder"),
        (Path("/proc/eltrack-test"), "cannot write there"),
    ]:
        result = CliRunner().invoke(app, ["campaign", str(spec), "--out", str(out)])
        assert result.exit_code == 2 and message in result.output, result.output
    before = dask.config.get("scheduler", None)
    result = CliRunner().invoke(
        app, ["campaign", str(spec), "--out", str(tmp_path / "o"), "--scheduler", "nohost"]
    )
    assert result.exit_code == 2 and "scheduler nohost:" in result.output, result.output
    assert dask.config.get("scheduler", None) == before
    # Checked before anything is printed or connected: one line, naming the problem.
    with socket.socket() as probe:  # a port nothing listens at once this closes
        probe.bind(("127.0.0.1", 0))
        closed = f"tcp://127.0.0.1:{probe.getsockname()[1]}"
    for address, reason in [
        ("nohost", "missing port number"),
        ("foo://x:1", "unknown address"),
        (closed, "cannot connect (Connection refused)"),
    ]:
        result = CliRunner().invoke(
            app, ["campaign", str(spec), "--out", str(tmp_path / "o"), "--scheduler", address]
        )
        lines = [line for line in result.output.splitlines() if line.strip()]
        assert result.exit_code == 2 and len(lines) == 1 and reason in lines[0], result.output
    # Something that accepts and says nothing (a dashboard's HTTP port): distributed's client
    # would wait on it for ever.
    from eltrack.campaign.run import check_scheduler_address

    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen()
        address = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        with pytest.raises(
            CampaignError, match=r"not a dask scheduler \(no handshake within 0.2 s\)"
        ):
            check_scheduler_address(address, timeout=0.2)
    # The spec's own count is checked even when --runs replaces it.
    spec.write_text(spec.read_text().replace("runs = 12", "runs = 0"))
    with pytest.raises(CampaignError, match="runs: Input should be greater than or equal to 1"):
        load_campaign(spec, runs=2)
    result = CliRunner().invoke(app, ["campaign", str(tmp_path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "is a folder, not a campaign spec" in result.output
    assert not (tmp_path / "o").exists()


def test_bad_toml_and_bad_command_line_exit_2(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("runs = [1,\n")
    result = CliRunner().invoke(app, ["campaign", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "malformed TOML" in result.output
    spec = write_spec(tmp_path)
    result = CliRunner().invoke(
        app, ["campaign", str(spec), "--out", str(tmp_path / "o"), "--set", "plant.mass_factor=1"]
    )
    assert result.exit_code == 2 and "varies this key" in result.output
    for option, message in [
        ("--workers", "--workers 0: must be at least 1"),
        ("--runs", "--runs 0: needs at least one run"),
        ("--chunk-size", "--chunk-size 0: must be at least 1"),
        ("--threads", "--threads 0: must be at least 1"),
    ]:
        result = CliRunner().invoke(
            app, ["campaign", str(spec), "--out", str(tmp_path / "o"), option, "0"]
        )
        assert result.exit_code == 2 and result.output.strip() == f"error: {message}"


def test_a_ctrl_c_while_the_spec_is_read_says_nothing_ran(tmp_path, monkeypatch):
    from eltrack.campaign import cli as campaign_cli

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(campaign_cli, "load_campaign", interrupted)
    out = tmp_path / "o"
    result = CliRunner().invoke(app, ["campaign", str(write_spec(tmp_path)), "--out", str(out)])
    assert result.exit_code == 130
    assert "interrupted before the campaign started: nothing was run" in result.output
    assert not out.exists()


def test_no_fork_server_means_spawned_workers_not_an_error(tmp_path, monkeypatch):
    import multiprocessing.forkserver

    from eltrack.campaign.forkserver import start_forkserver

    def refuse():
        raise OSError("AF_UNIX path too long")

    monkeypatch.setattr(multiprocessing.forkserver, "ensure_running", refuse)
    assert start_forkserver() is False
    # From the command, in a temporary folder too deep for a Unix socket's path: bad input
    # still gets its one line and exit status 2.
    deep = tmp_path / ("d" * 120)
    deep.mkdir()
    env = {**os.environ, "TMPDIR": str(deep)}
    out = subprocess.run(
        [*ELTRACK, "campaign", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
    )
    assert out.returncode == 2, out.stderr
    assert "file not found" in out.stderr and "Traceback" not in out.stderr


@pytest.mark.parametrize(
    ("pending", "size", "slots"),
    [(range(1000), 25, 2), ([i for i in range(300) if i % 70], 10, 4), (range(7), 100, 2)],
)
def test_chunks_cover_the_pending_runs_once_and_shrink_toward_the_end(pending, size, slots):
    pending = list(pending)
    chunks = plan_chunks(pending, size, slots)
    assert [i for c in chunks for i in c] == pending
    assert all(c == list(range(c[0], c[0] + len(c))) for c in chunks)
    sizes = [len(c) for c in chunks]
    assert max(sizes) <= size
    # Guided: no chunk takes more than a (2 * slots)-th of what is left from it on, and none is
    # cut below an eighth of the size unless its block of consecutive runs ends there.
    left = len(pending)
    for c in chunks:
        assert len(c) <= max(math.ceil(size / 8), math.ceil(left / (2 * slots)))
        ends_block = c[-1] + 1 not in pending
        assert len(c) >= math.ceil(size / 8) or ends_block or len(c) == left
        left -= len(c)


def test_files_a_varied_value_names_are_absolute_and_in_the_fingerprint(tmp_path, monkeypatch):
    # A choice of ship parameter files, named relative to the working directory: each run is
    # given the file absolutely (a worker of a cluster of the user's own works elsewhere),
    # and an edited file is another campaign (resuming would mix old and new runs).
    import shutil

    import eltrack

    ships = tmp_path / "ships"
    ships.mkdir()
    shipped = Path(eltrack.__file__).parent / "plants" / "data" / "cybership2.toml"
    for name in ("a.toml", "b.toml"):
        shutil.copy(shipped, ships / name)
    monkeypatch.chdir(tmp_path)
    extra = '[[vary]]\nkey = "plant.parameters"\ndistribution = "choice"\n'
    extra += 'values = ["ships/a.toml", "ships/b.toml"]\n'
    spec = write_spec(tmp_path, extra=extra)
    campaign = load_campaign(spec)
    drawn = {campaign.parameters(i)["plant.parameters"] for i in range(campaign.runs)}
    assert drawn == {"ships/a.toml", "ships/b.toml"}  # runs.csv keeps what the spec says
    given = {campaign.overrides(i)["plant.parameters"] for i in range(campaign.runs)}
    assert given == {str(ships / "a.toml"), str(ships / "b.toml")}
    before = campaign.fingerprint()["files"]
    assert set(before) == {"plant.parameters = ships/a.toml", "plant.parameters = ships/b.toml"}
    text = (ships / "b.toml").read_text()
    (ships / "b.toml").write_text(text.replace("23.8", "60.0", 1))
    after = load_campaign(spec).fingerprint()["files"]
    assert after["plant.parameters = ships/a.toml"] == before["plant.parameters = ships/a.toml"]
    assert after["plant.parameters = ships/b.toml"] != before["plant.parameters = ships/b.toml"]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        # One entry, one spelling: [01] would be varied beside [1] and reported as used.
        ('[[vary]]\nkey = "plant.initial_position[01]"\ndistribution = "uniform"\n'
         "low = 0.0\nhigh = 1.0\n", "expected a dotted key"),
        ('[[vary]]\nkey = "plant.damping_factor"\ndistribution = "uniform"\n'
         "low = -1e308\nhigh = 1e308\n", "high - low must be a finite number"),
        ('[[vary]]\nkey = "controller.sigma"\ndistribution = "choice"\n'
         "values = [0.1, 0.2]\nweights = [1e308, 1e308]\n", "a positive sum"),
        # A range reaching outside what the key accepts, found before anything runs.
        ('[[vary]]\nkey = "controller.rbf.nodes"\ndistribution = "integer"\n'
         "low = -5\nhigh = 10\n", r"value -5: .*greater than or equal to 1"),
        ('[[vary]]\nkey = "controller.loop_guard"\ndistribution = "uniform"\n'
         "low = 0.5\nhigh = 2.0\n", "less than 1"),
    ],
)  # fmt: skip
def test_specs_refused_before_anything_runs(tmp_path, extra, message):
    with pytest.raises(CampaignError, match=message):
        load_campaign(write_spec(tmp_path, extra=extra))


def test_a_range_up_to_an_open_bound_is_accepted(tmp_path):
    # loop_guard < 1: a uniform up to 1 never draws 1, so it is a valid range.
    extra = '[[vary]]\nkey = "controller.loop_guard"\ndistribution = "uniform"\n'
    extra += "low = 0.5\nhigh = 1.0\n"
    campaign = load_campaign(write_spec(tmp_path, extra=extra))
    assert all(0.5 <= campaign.parameters(i)["controller.loop_guard"] < 1.0 for i in range(20))


def test_unreadable_specs_and_manifests_and_large_run_indices(tmp_path):
    from eltrack.campaign.store import check_folder, chunk_path, finished_chunks

    latin = tmp_path / "latin.toml"
    latin.write_bytes(b'name = "caf\xe9"\n')
    with pytest.raises(CampaignError, match=r"not UTF-8 text \(byte 0xe9"):
        load_campaign(latin)
    campaign = load_campaign(write_spec(tmp_path))
    for text in ("[]", '{"fingerprint": []}'):
        folder = tmp_path / f"m{len(text)}"
        folder.mkdir()
        (folder / "campaign.json").write_text(text)
        with pytest.raises(CampaignError, match="unreadable; not a campaign folder"):
            check_folder(folder, campaign)
    # Run indices past seven digits keep their chunk files findable.
    path = chunk_path(tmp_path / "big", 10_000_000, 10_000_009)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"")
    assert [(a, b) for a, b, _ in finished_chunks(tmp_path / "big")] == [(10_000_000, 10_000_009)]


def test_an_error_quoting_brackets_is_printed_whole(tmp_path):
    spec = write_spec(tmp_path)
    spec.write_text(
        spec.read_text().replace("[set]\n", '[set]\n"plant.initial_position[0]" = 5.0\n')
    )
    result = CliRunner().invoke(app, ["campaign", str(spec), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "an [index] is for a campaign's [[vary]] keys" in result.output, result.output
    # Named where it was written: the spec's [set] table, not the command's --set.
    assert "scenario: [set] plant.initial_position[0]:" in " ".join(result.output.split())


def test_a_malformed_set_key_of_the_command_is_named_as_such(tmp_path):
    spec = write_spec(tmp_path)
    args = ["campaign", str(spec), "--out", str(tmp_path / "o"), "--set", "plant..x=1"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2
    assert "--set plant..x: malformed key" in " ".join(result.output.split()), result.output


RAISING_MODULE = """
import numpy as np

from eltrack_example_user_plant import coriolis, disturbance, inertia, gravity as _gravity


def gravity(p):
    # A model valid for theta up to 0.7 rad only (a table that ends there, say).
    if p[0] > 0.7:
        raise RuntimeError(f"theta beyond the table: {p[0]:.3f}")
    return _gravity(p)
"""


RAISING_SPEC = """
name = "raising"
scenario = "{scenario}"
runs = 4
seed = 3
[set]
"simulation.horizon" = 3.0
"simulation.late_start" = 1.0
[[vary]]
key = "reference.amplitude[0]"
distribution = "grid"
values = [0.1, 0.6]
"""


def test_a_model_that_raises_is_a_row_of_its_own(tmp_path, monkeypatch):
    # The chunk's batch call cannot say which run raised: each then runs alone, and only the
    # run whose model raised is a stopped row; the others are what `eltrack run` gives.
    from eltrack.campaign.plan import ChunkTask
    from eltrack.campaign.task import run_chunk
    from eltrack.status import MODEL_RAISED

    (tmp_path / "eltrack_example_user_plant.py").write_text(
        (ROOT / "examples/user_plant.py").read_text()
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    module = tmp_path / "raising.py"
    module.write_text(RAISING_MODULE)
    scenario = tmp_path / "raising.toml"
    scenario.write_text(
        (ROOT / "examples/user_plant.toml").read_text().replace('"user_plant.py"', f'"{module}"')
    )
    spec = tmp_path / "spec.toml"
    spec.write_text(RAISING_SPEC.format(scenario=scenario))
    campaign = load_campaign(spec)
    base = campaign.scenario.model_dump(mode="python")
    runs = tuple((i, campaign.overrides(i)) for i in range(campaign.runs))
    serial = run_chunk(ChunkTask(scenario=base, runs=runs, series_every=10, threads=1))
    threaded = run_chunk(ChunkTask(scenario=base, runs=runs, series_every=10, threads=2))
    # One compiled batch kernel, on one thread or on slices in two: the same bits.
    xr.testing.assert_identical(serial.drop_attrs(), threaded.drop_attrs())
    codes = serial["status_code"].values
    # Grid point 1 (amplitude 0.6 around 0.3 rad) passes 0.7 rad; point 0 never does.
    assert list(codes) == [OK, MODEL_RAISED, OK, MODEL_RAISED]
    for i in range(campaign.runs):
        alone = run_scenario(campaign.scenario_for(i))
        row = serial.sel(run=i)
        assert str(row["status"].values) == alone.attrs["status"]
        # The chunk's batch kernel and the single-run driver: two compilations.
        assert_close(float(row["rms_z1"]), compute_metrics(alone)["rms_z1"])
    assert "a model raised in the RK4 step to t = " in str(serial["status"].values[1])
    assert ": RuntimeError: theta beyond the table" in str(serial["status"].values[1])
    assert 0.0 < float(serial["stop_time"].values[1]) < 3.0


def test_a_user_module_is_named_absolutely_and_its_content_fixes_the_campaign(
    tmp_path, monkeypatch
):
    from eltrack.campaign.store import check_folder, write_manifest

    monkeypatch.chdir(tmp_path)
    (tmp_path / "eltrack_example_user_plant.py").write_text(
        (ROOT / "examples/user_plant.py").read_text()
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    Path("raising.py").write_text(RAISING_MODULE)
    Path("raising.toml").write_text(
        (ROOT / "examples/user_plant.toml").read_text().replace('"user_plant.py"', '"raising.py"')
    )
    Path("spec.toml").write_text(RAISING_SPEC.format(scenario="raising.toml"))
    campaign = load_campaign("spec.toml")
    # The workers may have another working directory: they get the file's absolute path.
    assert campaign.scenario.plant.module == str(tmp_path / "raising.py")
    (tmp_path / "out").mkdir()
    write_manifest(tmp_path / "out", campaign, {})
    assert check_folder("out", load_campaign("spec.toml"))
    # The same spec over an edited model is another campaign: no resume into its folder.
    Path("raising.py").write_text(RAISING_MODULE.replace("0.7", "0.8"))
    with pytest.raises(CampaignError, match="the file that plant.module names has changed"):
        check_folder("out", load_campaign("spec.toml"))


def test_overlapping_chunk_files_are_refused_by_name(tmp_path):
    from eltrack.campaign.store import finished_chunks

    chunks = tmp_path / "chunks"
    chunks.mkdir()
    for name in ("runs-0000000-0000003.npz", "runs-0000004-0000007.npz"):
        (chunks / name).touch()
    assert [(a, b) for a, b, _ in finished_chunks(tmp_path)] == [(0, 3), (4, 7)]
    (chunks / "runs-0000006-0000009.npz").touch()
    with pytest.raises(CampaignError, match=r"runs-0000006-0000009.npz and .*runs-0000004-0000007"):
        finished_chunks(tmp_path)


def test_interrupt_before_any_chunk_leaves_no_table(tmp_path):
    # Ctrl-C while the workers still compile: the folder has its manifest but no chunk; the
    # interrupt path must report 0 runs and write no runs.csv rather than fail on no data.
    from eltrack.campaign.cli import _partial_runs_csv
    from eltrack.campaign.store import write_manifest

    campaign = load_campaign(write_spec(tmp_path))
    out = tmp_path / "out"
    out.mkdir()
    write_manifest(out, campaign, {})
    assert _partial_runs_csv(out, campaign) == 0
    assert not (out / "runs.csv").exists()


def test_a_campaign_whose_every_chunk_failed_says_why(tmp_path, monkeypatch):
    # No run came back (say the workers cannot read the plant's module): the command lists
    # the failures and exits 1, with no table of runs it does not have.
    from eltrack.campaign import CampaignRun
    from eltrack.campaign import cli as campaign_cli
    from eltrack.campaign.store import combine

    def every_chunk_failed(campaign, out, **kwargs):
        return CampaignRun(
            dataset=combine([], campaign),
            runs_total=campaign.runs,
            runs_skipped=0,
            runs_done_now=0,
            failed_chunks=["runs 0-11: ScenarioError: plant.module: file not found: x.py"],
            compile_s={},
            wall_s=1.0,
            workers=2,
            chunk_size=4,
        )

    monkeypatch.setattr(campaign_cli, "run_campaign", every_chunk_failed)
    result = CliRunner().invoke(
        app, ["campaign", str(write_spec(tmp_path)), "--out", str(tmp_path / "o")]
    )
    text = result.output
    assert result.exit_code == 1, text
    assert "chunk failed: runs 0-11: ScenarioError: plant.module: file not found" in text
    assert "0 runs in" in text and "Traceback" not in text and "median" not in text


def test_the_lock_file_goes_with_the_lock_and_a_removed_one_locks_nothing(tmp_path, monkeypatch):
    # A second command that opened the lock file just before the first removed it gets a
    # lock on the removed file; a third makes the file anew and locks it. The second must see
    # that its file is gone and try the new one, held by the third: it stops.
    import fcntl

    from eltrack.campaign.store import LOCK_FILE, folder_lock

    out = tmp_path / "out"
    out.mkdir()
    first = folder_lock(out)
    first.__enter__()
    assert (out / LOCK_FILE).read_text() == f"pid {os.getpid()} on {socket.gethostname()}"
    third = folder_lock(out)
    flock = fcntl.flock
    events = []

    def first_ends_and_third_starts(handle, operation):
        if not events:
            events.append("first ends")
            first.__exit__(None, None, None)
            assert not (out / LOCK_FILE).exists()
            events.append("third starts")
            third.__enter__()
        flock(handle, operation)

    monkeypatch.setattr(fcntl, "flock", first_ends_and_third_starts)
    with (
        pytest.raises(CampaignError, match="another campaign command .* is running"),
        folder_lock(out),
    ):
        events.append("second holds it")
    monkeypatch.setattr(fcntl, "flock", flock)
    assert events == ["first ends", "third starts"]
    third.__exit__(None, None, None)
    assert list(out.iterdir()) == []
    # Free again: the next one gets it, and leaves nothing behind either.
    with folder_lock(out):
        assert (out / LOCK_FILE).is_file()
    assert list(out.iterdir()) == []
