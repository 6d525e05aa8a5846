"""The offline run end to end through the CLI, the run directory record and `companion report`.

Control-quality thresholds are asserted elsewhere (the control law's tests);
here: the files, the keys, the figures, the record round trip, the stop logic, errors.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from companion import cli
from companion.mission_file import load_mission
from companion.offline import run_offline
from companion.rundir import CSV_COLUMNS, RunDirError, Trajectory, read_trajectory, save_run, write_trajectory
from formation import metrics
from formation.mission import parse_mission
from formation.plan import plan_from_mission

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _main(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module", params=["static", "dynamic"])
def run(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(request.param) / "run"
    code, stdout, stderr = _main(["--mission", str(MISSIONS / f"{request.param}.yaml"), "--offline", "--out", str(out)])
    return {"scene": request.param, "out": out, "code": code, "stdout": stdout, "stderr": stderr}


def test_run_writes_the_files_and_prints_the_summary(run):
    assert run["code"] == 0, run["stderr"]
    out = run["out"]
    for name in ("trajectory.csv", "summary.json", "mission.yaml"):
        assert (out / name).is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert json.loads(run["stdout"]) == summary
    assert str(out) in run["stderr"]
    for key in metrics.SUMMARY_KEYS:
        assert key in summary, key
    assert summary["scene"] == run["scene"]
    assert summary["uavs"] == (4 if run["scene"] == "static" else 8)
    assert summary["mode"] == "offline" and summary["apf_method"] == "improved"
    assert summary["end_reason"] in ("hold", "duration")
    assert 0 < summary["sim_duration_s"] <= load_mission(MISSIONS / f"{run['scene']}.yaml").duration_s + 1e-9
    assert (summary["min_obstacle_clearance_m"] is None) == (run["scene"] == "dynamic")
    assert (summary["min_separation_other_group_m"] is None) == (run["scene"] == "static")
    assert summary["wall_s"] < 20.0  # the offline run is fast


def test_figures_are_non_empty_pngs(run):
    figures = run["out"] / "figures"
    expected = {
        "trajectories.png",
        "pairwise_distances.png",
        "speeds.png",
        "formation_error.png",
        "commanded_heading.png",
    }
    if run["scene"] == "static":
        expected.add("obstacle_distances.png")
    assert {p.name for p in figures.glob("*.png")} == expected
    for path in figures.glob("*.png"):
        data = path.read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 20_000, path.name


def test_trajectory_csv_round_trip_reproduces_the_summary(run):
    out = run["out"]
    header = (out / "trajectory.csv").read_text().splitlines()[0]
    assert tuple(header.split(",")) == CSV_COLUMNS
    traj = read_trajectory(out / "trajectory.csv")
    summary = json.loads((out / "summary.json").read_text())
    mission = load_mission(out / "mission.yaml")
    plan = plan_from_mission(mission)
    assert traj.names == plan.names
    assert traj.roles == tuple("leader" if lead else "follower" for lead in plan.is_leader)
    assert traj.groups == tuple(mission.groups[g].name for g in plan.group_index)
    assert traj.t_s[0] == 0.0 and np.all(np.diff(traj.t_s) > 0)
    np.testing.assert_allclose(traj.pos_m[0, :, :2], [v.position_m for v in mission.vehicles])
    again = metrics.summarise(plan, traj.t_s, traj.pos_m, traj.vel_m_s, traj.cmd_vel_m_s, scene=mission.scene)
    for key in ("collisions", "uavs", "sim_duration_s"):
        assert again[key] == summary[key]
    for key in ("min_separation_m", "min_obstacle_clearance_m", "leader_goal_error_m", "formation_error_final_rms_m"):
        if summary[key] is None:
            assert again[key] is None
        else:
            assert again[key] == pytest.approx(summary[key], abs=1e-4)
    assert again["heading_jitter_rad_s"] == pytest.approx(summary["heading_jitter_rad_s"], rel=1e-3)


def test_report_redraws_the_figures_and_prints_the_summary(run):
    out = run["out"]
    for path in (out / "figures").glob("*.png"):
        path.unlink()
    code, stdout, stderr = _main(["report", str(out)])
    assert code == 0, stderr
    assert json.loads(stdout) == json.loads((out / "summary.json").read_text())
    pngs = list((out / "figures").glob("*.png"))
    assert len(pngs) >= 5 and all(p.stat().st_size > 20_000 for p in pngs)


def test_classic_apf_is_recorded(tmp_path):
    code, stdout, stderr = _main(
        [
            "--mission",
            str(MISSIONS / "static.yaml"),
            "--offline",
            "--apf",
            "classic",
            "--out",
            str(tmp_path / "c"),
            "--no-figures",
        ]
    )
    assert code == 0, stderr
    assert json.loads(stdout)["apf_method"] == "classic"
    assert not (tmp_path / "c" / "figures").exists()


def test_a_run_that_collides_exits_6_and_says_so_in_its_last_line(tmp_path):
    """The paper's method as written flies the static scene into an obstacle (README's table): flown to
    its hold, but never a success."""
    code, stdout, stderr = _main(
        [
            "--mission",
            str(MISSIONS / "static.yaml"),
            "--offline",
            "--apf",
            "paper",
            "--out",
            str(tmp_path / "p"),
            "--no-figures",
        ]
    )
    summary = json.loads(stdout)
    assert summary["collisions"] > 0 and summary["end_reason"] == "hold"
    assert code == summary["exit_code"] == 6 == json.loads((tmp_path / "p" / "summary.json").read_text())["exit_code"]
    last = stderr.strip().splitlines()[-1]
    assert last == f"companion: error: {summary['error']}", stderr
    assert summary["error"].startswith("unsafe (safety distance 5 m): reported: ")
    assert f"{summary['collisions']} collision" in summary["error"] and "closest obstacle" in summary["error"]


def test_a_safe_run_that_does_not_hold_keeps_exit_1(tmp_path):
    mission = MISSIONS / "static.yaml"
    short = tmp_path / "short.yaml"
    short.write_text(mission.read_text().replace("duration_s: 240", "duration_s: 20"))
    assert "duration_s: 20" in short.read_text()
    code, stdout, stderr = _main(["--mission", str(short), "--offline", "--out", str(tmp_path / "s"), "--no-figures"])
    assert code == 1 and json.loads(stdout)["error"].startswith("the goal was not held"), stderr
    assert stderr.strip().splitlines()[-1].startswith("companion: error: the goal was not held")


def test_default_out_dir_is_scene_and_utc_timestamp(tmp_path):
    now = dt.datetime(2026, 12, 13, 2, 30, 5, tzinfo=dt.timezone.utc)
    first = cli.default_out_dir("static", now, base=tmp_path)
    assert first == tmp_path / "static-20261213T023005Z"
    first.mkdir()
    assert cli.default_out_dir("static", now, base=tmp_path) == tmp_path / "static-20261213T023005Z-2"


# ---------------------------------------------------------------- stop logic of the offline loop


def _mission(**overrides):
    data = {
        "scene": "tiny",
        "duration_s": 30,
        "hold_s": 2.0,
        "groups": [
            {
                "name": "g",
                "goal_m": [5, 5],
                "altitude_m": 10,
                "vehicles": [{"name": "l", "role": "leader", "position_m": [5, 5]}],
            }
        ],
    }
    data.update(overrides)
    return parse_mission(data)


def test_a_vehicle_resting_at_its_goal_ends_after_the_hold_time():
    result = run_offline(_mission())
    assert result.end_reason == "hold"
    assert result.trajectory.t_s[-1] == pytest.approx(2.0)
    np.testing.assert_allclose(result.trajectory.pos_m[:, 0], [[5, 5, 10]] * len(result.trajectory.t_s), atol=1e-9)


def test_the_run_stops_at_the_duration():
    mission = _mission(
        duration_s=1.0,
        hold_s=0.5,
        groups=[
            {
                "name": "g",
                "goal_m": [500, 0],
                "altitude_m": 10,
                "vehicles": [{"name": "l", "role": "leader", "position_m": [0, 0], "velocity_m_s": [2, 0]}],
            }
        ],
    )
    result = run_offline(mission)
    assert result.end_reason == "duration"
    traj = result.trajectory
    assert traj.t_s[-1] == pytest.approx(1.0) and len(traj.t_s) == 21
    assert traj.pos_m[-1, 0, 0] > 1.5  # it flew east, starting with its initial velocity
    np.testing.assert_allclose(traj.vel_m_s[0, 0], [2, 0, 0])


# ---------------------------------------------------------------- the record itself


def _tiny_trajectory(n_t=3):
    rng = np.random.default_rng(0)
    shape = (n_t, 2, 3)
    return Trajectory(
        t_s=np.arange(n_t) * 0.05,
        pos_m=rng.normal(size=shape),
        vel_m_s=rng.normal(size=shape),
        cmd_vel_m_s=rng.normal(size=shape),
        names=("a", "b"),
        groups=("g", "g"),
        roles=("leader", "follower"),
    )


def test_write_read_trajectory_round_trip(tmp_path):
    traj = _tiny_trajectory()
    write_trajectory(tmp_path / "t.csv", traj)
    back = read_trajectory(tmp_path / "t.csv")
    assert (back.names, back.groups, back.roles) == (traj.names, traj.groups, traj.roles)
    for field in ("t_s", "pos_m", "vel_m_s", "cmd_vel_m_s"):
        np.testing.assert_allclose(getattr(back, field), getattr(traj, field), atol=1e-6)
    rows = (tmp_path / "t.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 * 2 and rows[1].split(",")[1:4] == ["a", "g", "leader"]


def test_malformed_trajectory_csv_is_a_one_line_error(tmp_path):
    write_trajectory(tmp_path / "t.csv", _tiny_trajectory())
    lines = (tmp_path / "t.csv").read_text().splitlines()
    (tmp_path / "short.csv").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(RunDirError, match="whole number of samples"):
        read_trajectory(tmp_path / "short.csv")
    (tmp_path / "bad.csv").write_text("\n".join(lines[:2] + [lines[2].replace("follower,", "follower,x")]) + "\n")
    with pytest.raises(RunDirError, match="bad number"):
        read_trajectory(tmp_path / "bad.csv")
    (tmp_path / "hdr.csv").write_text("time,x\n")
    with pytest.raises(RunDirError, match="expected the columns"):
        read_trajectory(tmp_path / "hdr.csv")


def test_save_run_is_the_shared_writer(tmp_path):
    mission = _mission()
    result = run_offline(mission)
    summary = save_run(
        tmp_path / "r",
        plan=result.plan,
        trajectory=result.trajectory,
        scene="tiny",
        mission_path=None,
        wall_s=0.1,
        extra={"mode": "live"},
        figures=False,
    )
    assert summary["mode"] == "live" and summary["uavs"] == 1
    assert json.loads((tmp_path / "r" / "summary.json").read_text()) == summary


# ---------------------------------------------------------------- errors


def test_bad_mission_file_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text((MISSIONS / "static.yaml").read_text().replace("radius_m: 8", "radius_m: -8"))
    proc = subprocess.run(
        [sys.executable, "-m", "companion", "--mission", str(bad), "--offline", "--out", str(tmp_path / "out")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "obstacles[0].radius_m" in lines[0]
    assert proc.stdout == ""
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--mission", "/nonexistent/m.yaml", "--offline"], "cannot read"),
        (["report", "/nonexistent/run"], "not a run directory"),
    ],
)
def test_bad_paths_are_one_line_and_exit_2(argv, needle):
    code, stdout, stderr = _main(argv)
    assert code == 2 and stdout == ""
    assert len(stderr.strip().splitlines()) == 1 and needle in stderr


def test_report_of_a_directory_without_a_trajectory_fails_cleanly(tmp_path):
    (tmp_path / "summary.json").write_text("{}")
    code, _, stderr = _main(["report", str(tmp_path)])
    assert code == 2 and "trajectory.csv" in stderr and len(stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("ready", [True, False])
def test_a_run_says_it_compiles_the_kernels_only_when_their_cache_is_not_ready(ready, monkeypatch, tmp_path):
    from formation import kernel_cache, warmup

    warmup.prepare()  # what a run does before it flies (importing compiles nothing)
    assert kernel_cache.ready()  # the kernels are compiled or loaded: their cache is written
    monkeypatch.setattr(kernel_cache, "ready", lambda: ready)
    argv = ["--mission", str(MISSIONS / "static.yaml"), "--offline", "--no-figures", "--out", str(tmp_path / "run")]
    code, _, stderr = _main(argv)
    assert code == 0
    assert ("companion: compiling the control step" in stderr) is not ready
