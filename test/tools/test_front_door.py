"""What a newcomer meets first: the README's commands as written, the tools' first answers.

The README's ``-p axes:="[x, y]"`` (YAML 1.1 reads the bare ``y`` as true, and
rcl refuses the mixed list), parameter files merged as ROS merges them (a
node's own section over ``/**`` whatever their order), and the command line's
answers to the first mistakes: an ordinary bag given to ``identify``, a folder
of bags given to ``replay``; tables and ``--help`` that a terminal does not
break; the scripts the README names run as written; packaging that says what
the package needs.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import textwrap
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np
import pytest
import yaml

from rfsea_core import identification as ident
from rfsea_core.params import read_parameter_file
from rfsea_ros.cli import design
from rfsea_ros.cli.identify import tuning_table
from rfsea_ros.cli.main import build_parser, main
from rfsea_ros.ros.executable import (
    HELP_WIDTH,
    quote_axis_lists,
    quote_axis_lists_in_file,
    wildcard_sections_first,
)

REPO = Path(__file__).resolve().parents[2]
README = (REPO / "README.md").read_text(encoding="utf-8")


def one_line_error(capsys, status: int, *fragments: str) -> str:
    err = capsys.readouterr().err.strip()
    assert status == 1, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in err, err
    return err


# -- -p axes:="[x, y]" ------------------------------------------------------------------------


def readme_axes_commands() -> list[list[str]]:
    """Every README command line that sets ``axes:=``, split as bash splits it."""
    return [
        shlex.split(line)
        for line in README.splitlines()
        if "axes:=" in line and line.lstrip().startswith(("ros2 run", "stage"))
    ]


def test_the_readme_shows_the_axes_list_with_a_bare_y():
    lists = [a for cmd in readme_axes_commands() for a in cmd if a.startswith("axes:=")]
    assert "axes:=[x, y]" in lists  # what bash hands over for -p axes:="[x, y]"


@pytest.mark.parametrize(
    "value, expected",
    [
        ("[x, y]", "['x', 'y']"),
        ("[x,y]", "['x', 'y']"),
        ("[y]", "['y']"),
        ("[ Y , x ]", "['y', 'x']"),
    ],
)
def test_a_list_of_bare_axes_is_quoted_for_rcl(value, expected):
    argv = ["stage", "--ros-args", "-p", f"axes:={value}", "--param", f"hand_axes:={value}"]
    assert quote_axis_lists(argv) == [
        "stage",
        "--ros-args",
        "-p",
        f"axes:={expected}",
        "--param",
        f"hand_axes:={expected}",
    ]
    # quoted, they are strings to any YAML reader (rcl's own: test/ros/test_executables.py)
    assert yaml.safe_load(expected) == [a.strip().lower() for a in value.strip("[]").split(",")]


@pytest.mark.parametrize(
    "argv",
    [
        ["stage", "--ros-args", "-p", "axis:=y"],  # a scalar: the nodes take true as y
        ["stage", "--ros-args", "-p", "axes:=[x, z]"],  # not only axes: rcl says what is wrong
        ["stage", "--ros-args", "-p", "gains:=[1, 2]"],
        ["stage", "--ros-args", "-r", "axes:=[x, y]"],  # not a parameter
        ["stage", "axes:=[x, y]"],  # outside --ros-args: refused later, as it is
        ["stage", "--ros-args", "--", "-p", "axes:=[x, y]"],
    ],
)
def test_other_arguments_are_left_as_they_are(argv):
    assert quote_axis_lists(argv) == argv


def test_a_parameter_files_lists_of_bare_axes_are_quoted_too():
    text = "/**:\n  ros__parameters:\n    axes: [x, y]  # both\n    hand_axes: [y]\n"
    quoted = quote_axis_lists_in_file(text)
    assert quoted == (
        "/**:\n  ros__parameters:\n    axes: ['x', 'y']  # both\n    hand_axes: ['y']\n"
    )
    assert quote_axis_lists_in_file("x:\n  gains: [1, 2]\n  name: y\n") is None


# -- parameter files as ROS merges them -------------------------------------------------------

NODE = """\
# the estimator's own values
force_estimator:
  ros__parameters:
    x:
      load_mass: 30.0  # kg
"""
WILDCARD = """\
/**:
  ros__parameters:
    x:
      load_mass: 27.0
      load_damping: 150.0
"""


def test_wildcard_sections_move_first_as_whole_blocks():
    reordered = wildcard_sections_first(NODE + WILDCARD)
    assert reordered is not None
    assert reordered.index("/**:") < reordered.index("force_estimator:")
    assert sorted(reordered.splitlines()) == sorted((NODE + WILDCARD).splitlines())
    assert yaml.safe_load(reordered) == yaml.safe_load(NODE + WILDCARD)  # the same mapping


@pytest.mark.parametrize("text", [WILDCARD + NODE, NODE, WILDCARD, "{'/**': {}}\n"])
def test_a_file_in_order_is_left_as_it_is(text):
    assert wildcard_sections_first(text) is None


@pytest.mark.parametrize("node_first", [True, False], ids=["node first", "wildcard first"])
def test_the_offline_tools_merge_as_ros_whatever_the_order(tmp_path, node_first):
    path = tmp_path / "p.yaml"
    path.write_text(NODE + WILDCARD if node_first else WILDCARD + NODE)
    merged = read_parameter_file(path)
    assert merged["x"] == {"load_mass": 30.0, "load_damping": 150.0}


# -- the command line's first answers ---------------------------------------------------------


def test_identify_on_a_drive_bag_says_it_is_no_calibration_run(tmp_path, capsys):
    status = main(["identify", str(REPO / "bags" / "thesis_drive"), "-o", str(tmp_path / "p.yaml")])
    err = one_line_error(capsys, status, "not a calibration run", "load cell reads up to 50 N")
    assert "one tone (8 Hz" in err and "rfsea simulate calibration" in err
    assert "amplitude" not in err
    assert not (tmp_path / "p.yaml").exists()


def test_a_constant_torque_is_no_calibration_run_either(tmp_path, capsys):
    bag = REPO / "bags" / "thesis_no_drive"  # the thesis's case 1: no motor drive
    status = main(["identify", str(bag), "-o", str(tmp_path / "p.yaml"), "--period", "0.5"])
    one_line_error(capsys, status, "not a calibration run", "motor torque is constant")


def test_tune_prints_the_commands_it_suggests_whole():
    curve = ident.TuningCurve(np.array([5.0, 12.0, 40.0]), np.array([0.6, 0.4, 0.5]), 12.0, 0.4)
    text = tuning_table(curve, "x")
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= 100
    assert "  rfsea replay BAG -o OUTPUT --force-bandwidth-hz 12" in lines
    assert any(line.strip().startswith("--ros-args -p force_bandwidth_hz:=12 ") for line in lines)
    for flag in ("--force-bandwidth-hz", "force_bandwidth_hz:=12"):
        assert sum(flag in line for line in lines) == 1  # on one line, not split


@pytest.mark.parametrize("command", ["replay", "report", "identify", "tune"])
def test_a_folder_of_bags_points_to_batch(tmp_path, capsys, command):
    args = [command, str(REPO / "bags")]
    if command != "tune":
        args += ["-o", str(tmp_path / "out")]
    status = main(args)
    one_line_error(capsys, status, "is a folder of", f"rfsea batch {command}")
    assert "FileNotFoundError" not in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_directory_without_metadata_is_no_bag(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    status = main(["replay", str(tmp_path / "empty"), "-o", str(tmp_path / "out")])
    one_line_error(capsys, status, "is not a bag", "metadata.yaml")


def test_the_design_tables_columns_line_up():
    import rfsea_core

    text = design.design_report(rfsea_core.ActuatorParams(), 2)
    table = text.split("plant off Table 1")[1].splitlines()[2:]
    assert len(table) >= 7
    slashes = {tuple(m.start() for m in re.finditer("/", line)) for line in table}
    assert len(slashes) == 1, "\n".join(table)  # every row's slashes in the same columns
    assert all(len(line) <= 100 for line in text.splitlines())


def subcommands(parser: argparse.ArgumentParser, prefix=()):
    yield prefix, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from subcommands(sub, (*prefix, name))


@pytest.mark.parametrize("columns", ["40", "300"])
def test_every_help_is_as_wide_as_the_nodes_whatever_the_terminal(monkeypatch, columns):
    monkeypatch.setenv("COLUMNS", "100")
    reference = {name: p.format_help() for name, p in subcommands(build_parser())}
    monkeypatch.setenv("COLUMNS", columns)
    helps = {name: p.format_help() for name, p in subcommands(build_parser())}
    assert {("batch", "replay"), ("replay",), ()} <= set(helps)
    assert helps == reference
    widest = max(len(line) for text in helps.values() for line in text.splitlines())
    assert 90 <= widest <= HELP_WIDTH


def test_the_scripts_the_readme_and_contributing_name_run_as_written():
    text = README + (REPO / "CONTRIBUTING.md").read_text(encoding="utf-8")
    named = sorted(set(re.findall(r"scripts/(\w+\.py)", text)))
    assert len(named) >= 8
    for name in named:
        path = REPO / "scripts" / name
        assert path.is_file(), name
        assert os.access(path, os.X_OK), f"{name} is not executable"
        assert path.read_text().startswith("#!/usr/bin/env python3\n"), name


def test_package_xml_lists_what_setup_py_installs_from_pypi():
    depends = [e.text for e in ElementTree.parse(REPO / "package.xml").getroot()]
    for package in ("numpy", "scipy", "yaml", "matplotlib", "rosbags"):
        assert any(d and package in d for d in depends), package


def test_contributing_names_every_script_make_benchmark_runs():
    makefile = (REPO / "Makefile").read_text()
    recipe = makefile.split("\nbenchmark:")[1].split("\n\n")[0]
    run = re.findall(r"scripts/(\w+\.py)", recipe)
    assert len(run) >= 10
    contributing = (REPO / "CONTRIBUTING.md").read_text()
    paragraph = next(p for p in contributing.split("\n\n") if "make benchmark" in p)
    for script in run:
        assert script in paragraph, script
    count = re.search(r"runs (\w+) scripts", " ".join(paragraph.split()))
    words = dict(
        zip("one two three four five six seven eight nine ten eleven twelve".split(), range(1, 13))
    )
    assert count is None or words.get(count.group(1)) == len(run), count
    assert textwrap.dedent(paragraph)  # the paragraph is there
