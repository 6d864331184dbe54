"""``rfsea batch``: many bags at once, one summary, complete outputs only.

Every figure of the summary is checked against the single-bag tool run on its
own (the batch reuses what replay, report and identify compute) or against
the files the batch wrote; a failing bag fails alone; a second run skips what
is done; Ctrl-C leaves whole outputs and no temporaries; a local Dask cluster
gives what the process pool gives.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import rfsea_core
from rfsea_core.scenarios import scenario
from rfsea_ros.bag.replayer import replay
from rfsea_ros.bag.simulated import write_simulation_bag
from rfsea_ros.bag.writer import is_bag_directory
from rfsea_ros.cli.batch import run_batch
from rfsea_ros.cli.main import main

REPO = Path(__file__).resolve().parents[2]


def make_bags(directory: Path, count: int, seconds: float = 0.6, axes: str = "xy") -> list[Path]:
    params = rfsea_core.ActuatorParams()
    case = scenario("thesis_drive").with_duration(seconds)
    directory.mkdir(parents=True, exist_ok=True)
    return [
        write_simulation_bag(
            directory / f"run_{n}",
            {a: case.run(params, 1e-3, seed=10 * n + i) for i, a in enumerate(axes)},
            {a: params for a in axes},
        )
        for n in range(count)
    ]


def read_summary(directory: Path) -> list[dict[str, str]]:
    with open(directory / "summary.csv", encoding="utf-8") as stream:
        return list(csv.DictReader(stream))


@pytest.fixture(scope="module")
def three_bags(tmp_path_factory) -> list[Path]:
    return make_bags(tmp_path_factory.mktemp("bags"), 3)


def hidden(directory: Path) -> list[str]:
    return [p.name for p in directory.iterdir() if p.name.startswith(".")]


def test_replay_of_many_bags_equals_each_replay_on_its_own(three_bags, tmp_path, capsys):
    out = tmp_path / "out"
    status = main(["batch", "replay", *map(str, three_bags), "-o", str(out), "--workers", "2"])
    printed = capsys.readouterr()
    assert status == 0, printed.err
    assert "3 done, 0 skipped, 0 failed" in printed.out
    rows = read_summary(out)
    assert [(r["bag"], r["axis"]) for r in rows] == [(b.name, a) for b in three_bags for a in "xy"]
    for bag in three_bags:
        assert is_bag_directory(out / bag.name / f"{bag.name}_estimated")
        alone = replay(bag, tmp_path / f"alone_{bag.name}")
        for axis in "xy":
            [row] = [r for r in rows if r["bag"] == bag.name and r["axis"] == axis]
            spring, estimate, count = alone.errors_against[axis]["load cell"]
            assert float(row["estimate_rms_n"]) == pytest.approx(estimate, rel=1e-5)
            assert float(row["spring_rms_n"]) == pytest.approx(spring, rel=1e-5)
            assert int(row["error_samples"]) == count
            assert int(row["samples"]) == alone.axes[axis].samples == 600
            assert row["status"] == "done"
            assert 0.1 < float(row["estimate_rms_n"]) < float(row["spring_rms_n"])  # physics
    markdown = (out / "summary.md").read_text()
    assert markdown.count("| run_") == 6 and "3 done" in markdown
    assert hidden(out) == []


def test_bags_already_done_are_skipped_and_still_summed_up(three_bags, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["batch", "replay", *map(str, three_bags[:2]), "-o", str(out), "-q"]) == 0
    first = read_summary(out)
    stamp = (out / "run_0" / "result.json").stat().st_mtime_ns
    capsys.readouterr()
    assert main(["batch", "replay", *map(str, three_bags), "-o", str(out), "--workers", "1"]) == 0
    printed = capsys.readouterr().out
    assert "skipped (done before; --overwrite runs them again): run_0, run_1" in printed
    assert "1 done, 2 skipped, 0 failed" in printed
    rows = read_summary(out)
    assert [r["status"] for r in rows] == ["skipped"] * 4 + ["done"] * 2
    for old, new in zip(first, rows):
        assert {k: v for k, v in old.items() if k != "status"} == {
            k: v for k, v in new.items() if k != "status"
        }
    assert (out / "run_0" / "result.json").stat().st_mtime_ns == stamp  # not run again


def test_a_failing_bag_fails_alone_with_its_reason(three_bags, tmp_path, capsys):
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "metadata.yaml").write_text("rosbag2_bagfile_information: [this is not\n")
    out = tmp_path / "out"
    status = main(["batch", "replay", str(three_bags[0]), str(broken), "-o", str(out), "-q"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 1
    assert len(err) == 1 and err[0].startswith("rfsea batch replay: broken: failed: "), err
    assert "Traceback" not in err[0]
    rows = read_summary(out)
    assert [(r["bag"], r["status"]) for r in rows] == [
        ("run_0", "done"),
        ("run_0", "done"),
        ("broken", "failed"),
    ]
    assert rows[2]["reason"] and rows[2]["reason"] in err[0]
    assert not (out / "broken").exists() and hidden(out) == []


def test_mistakes_about_the_bags_are_one_line_before_any_work(three_bags, tmp_path, capsys):
    other = tmp_path / "other" / "run_0"
    other.parent.mkdir()
    os.symlink(three_bags[0], other)
    out = tmp_path / "out"
    status = main(["batch", "replay", str(three_bags[0]), str(other), "-o", str(out)])
    err = capsys.readouterr().err.strip()
    assert status == 1 and "two bags named run_0" in err and len(err.splitlines()) == 1
    status = main(["batch", "replay", str(three_bags[0].parent), "-o", str(out)])
    err = capsys.readouterr().err.strip()
    assert status == 1 and "is a folder of 3 bags" in err and "rfsea batch replay" in err
    assert not out.exists()
    status = main(["batch", "replay", str(three_bags[0]), "-o", str(out), "--workers", "0"])
    assert status == 1 and "--workers must be 1 or more" in capsys.readouterr().err


def test_identify_many_bags_sums_up_the_identified_parameters(tmp_path, capsys):
    calibration = REPO / "bags" / "calibration"
    drive = REPO / "bags" / "thesis_drive"
    out = tmp_path / "out"
    status = main(["batch", "identify", str(calibration), str(drive), "-o", str(out), "-q"])
    err = capsys.readouterr().err
    assert status == 1 and "thesis_drive: failed: axis x: too little excitation" in err
    assert "this is not a calibration run" in err
    [row, failed] = read_summary(out)
    assert failed["status"] == "failed" and failed["bag"] == "thesis_drive"
    written = rfsea_core.load_params(out / "calibration" / "params.yaml", "x")
    truth = rfsea_core.ActuatorParams()  # the calibration bag's stage is Table 1
    for name in ("motor_inertia", "load_mass", "load_damping", "spring_stiffness"):
        assert float(row[name]) == pytest.approx(getattr(written, name), rel=1e-5)
        assert float(row[name]) == pytest.approx(getattr(truth, name), rel=0.02)
        assert float(row[f"{name}_std"]) > 0
    assert (out / "calibration" / "identify.txt").read_text().count("wrote ") == 2


def test_report_many_bags_sums_up_errors_and_lags(three_bags, tmp_path):
    replayed = tmp_path / "replayed"
    run_batch("replay", three_bags[:2], replayed, workers=1)
    estimated = [replayed / b.name / f"{b.name}_estimated" for b in three_bags[:2]]
    out = tmp_path / "reports"
    outcome = run_batch("report", estimated, out, workers=2)
    assert [r.status for r in outcome.results] == ["done", "done"]
    rows = read_summary(out)
    replay_rows = read_summary(replayed)
    assert len(rows) == 4
    for row, replayed_row in zip(rows, replay_rows):
        assert (out / row["bag"] / "summary.md").is_file()
        assert (out / row["bag"] / f"forces_{row['axis']}.png").is_file()
        # the report's RMS over the whole record, the replay's after its first 0.2 s
        assert float(row["estimate_rms_n"]) >= 0.5 * float(replayed_row["estimate_rms_n"])
        assert float(row["spring_rms_n"]) == pytest.approx(
            float(replayed_row["spring_rms_n"]), rel=0.2
        )
        assert abs(float(row["estimate_lag_ms"])) < 5.0  # the estimate is not late
        assert math.isnan(float(row["smoothed_rms_n"] or "nan"))  # not in these bags


def test_local_dask_cluster_gives_what_the_pool_gives(three_bags, tmp_path):
    import distributed  # the test extra installs it: CI must not skip this silently

    pool = run_batch("replay", three_bags, tmp_path / "pool", workers=2)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        on_dask = run_batch(
            "replay", three_bags, tmp_path / "dask", scheduler=cluster.scheduler_address
        )
    assert [r.status for r in on_dask.results] == ["done"] * 3, on_dask.results
    assert read_summary(tmp_path / "dask") == read_summary(tmp_path / "pool")
    assert [r.rows for r in pool.results] == [r.rows for r in on_dask.results]
    for bag in three_bags:
        assert is_bag_directory(tmp_path / "dask" / bag.name / f"{bag.name}_estimated")


def test_an_unreachable_scheduler_is_one_line(three_bags, tmp_path, capsys):
    import distributed  # noqa: F401  (the test extra installs it)

    args = ["batch", "replay", str(three_bags[0]), "-o", str(tmp_path / "o")]
    status = main([*args, "--scheduler", "tcp://127.0.0.1:9"])
    err = capsys.readouterr().err.strip()
    assert status == 1 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in err, err
    assert len(err.splitlines()) == 1


def test_the_workers_need_no_ros(tmp_path):
    probe = (
        "import json, sys; import rfsea_ros.cli.batch, rfsea_ros.bag.replayer; "
        "print(json.dumps(sorted(sys.modules)))"
    )
    result = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120
    )
    modules = json.loads(result.stdout.splitlines()[-1])
    assert "rfsea_ros.cli.batch" in modules
    assert not [m for m in modules if m.split(".")[0] in ("rclpy", "dask", "distributed")]


def test_ctrl_c_leaves_complete_outputs_only(tmp_path):
    bags = make_bags(tmp_path / "bags", 6, seconds=4.0)
    out = tmp_path / "out"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "rfsea_ros.cli",
            "batch",
            "replay",
            *map(str, bags),
            "-o",
            str(out),
            "--workers",
            "2",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 300
        while not list(out.glob("*/result.json")):  # the first bag complete
            assert process.poll() is None, process.communicate()
            assert time.monotonic() < deadline, "no bag completed"
            time.sleep(0.05)
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err, err
    complete = sorted(p.name for p in out.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert 1 <= len(complete) < 6, complete
    for name in complete:  # every output there is whole
        assert (out / name / "result.json").is_file()
        assert is_bag_directory(out / name / f"{name}_estimated")
    assert hidden(out) == []
    assert {r["bag"] for r in read_summary(out) if r["status"] == "done"} == set(complete)


def test_a_directory_that_is_no_batch_output_is_never_replaced(three_bags, tmp_path, capsys):
    out = tmp_path / "out"
    (out / "run_0").mkdir(parents=True)
    (out / "run_0" / "thesis.tex").write_text("a chapter")
    for extra in ([], ["--overwrite"]):
        status = main(["batch", "replay", str(three_bags[0]), "-o", str(out), *extra])
        err = capsys.readouterr().err.strip()
        assert status == 1 and "exists and is no output of 'rfsea batch'" in err, err
        assert (out / "run_0" / "thesis.tex").read_text() == "a chapter"
