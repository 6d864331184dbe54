"""The Foxglove and PlotJuggler layouts: they parse, and they plot what ``rfsea replay`` writes.

Both show per axis the forces (load cell, spring force, estimate, fixed-lag
smoothed), the errors against the load cell and the estimate's standard
deviation.  Every topic they name is one a replayed bag holds, or one the
live nodes publish (the smoothed estimate and the std, in recordings).
"""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

import rfsea_core
from rfsea_core.scenarios import scenario
from rfsea_ros import contract
from rfsea_ros.bag.replayer import replay
from rfsea_ros.bag.simulated import write_simulation_bag

REPO = Path(__file__).resolve().parents[2]
FOXGLOVE = REPO / "layouts" / "rfsea_foxglove.json"
PLOTJUGGLER = REPO / "layouts" / "rfsea_plotjuggler.xml"
#: Published live (force_estimator, actuator_driver), not written by rfsea replay.
LIVE_ONLY = {
    f(a) for a in contract.AXES for f in (contract.smoothed_force_topic, contract.force_std_topic)
}


@pytest.fixture(scope="module")
def replayed_topics(tmp_path_factory) -> set[str]:
    """The topics of a two-axis bag replayed by rfsea replay."""
    directory = tmp_path_factory.mktemp("layouts")
    params = rfsea_core.ActuatorParams()
    case = scenario("thesis_drive").with_duration(0.3)
    bag = write_simulation_bag(
        directory / "sim",
        {a: case.run(params, 1e-3, seed=i) for i, a in enumerate("xy")},
        {"x": params, "y": params},
    )
    replay(bag, directory / "replayed")
    with AnyReader([directory / "replayed"]) as reader:
        return {connection.topic for connection in reader.connections}


def foxglove_panels(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return foxglove_panels(node["first"]) + foxglove_panels(node["second"])


def foxglove_topics() -> tuple[set[str], dict[str, list[str]]]:
    """The bag topics the Foxglove layout reads, and each plot's message paths."""
    layout = json.loads(FOXGLOVE.read_text(encoding="utf-8"))
    panels = foxglove_panels(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"])  # every panel placed, none twice
    scripts = {}
    for node in layout["userNodes"].values():
        inputs = re.search(r"inputs = \[([^\]]*)\]", node["sourceCode"]).group(1)
        output = re.search(r'output = "([^"]+)"', node["sourceCode"]).group(1)
        scripts[output] = re.findall(r'"([^"]+)"', inputs)
    topics, paths = set(), {}
    for panel, config in layout["configById"].items():
        assert panel.startswith("Plot!")
        paths[config["title"]] = [p["value"] for p in config["paths"]]
        for value in paths[config["title"]]:
            topic = value.split(".", 1)[0]
            topics.update(scripts[topic] if topic in scripts else [topic])
    return topics, paths


def plotjuggler_topics() -> tuple[set[str], dict[str, list[str]]]:
    """The bag topics the PlotJuggler layout reads, and each plot's curves."""
    root = ElementTree.parse(PLOTJUGGLER).getroot()
    snippets = {}
    for snippet in root.iter("snippet"):
        sources = [snippet.findtext("linked_source")] + [
            v.text for v in snippet.find("additional_sources")
        ]
        assert "value" in snippet.findtext("function") and "v1" in snippet.findtext("function")
        snippets[snippet.get("name")] = sources
    topics, curves = set(), {}
    for area in root.iter("DockArea"):
        curves[area.get("name")] = [c.get("name") for c in area.iter("curve")]
        for name in curves[area.get("name")]:
            for series in snippets.get(name, [name]):
                topic, field = re.fullmatch(r"(/.+)/wrench/force/([xyz])", series).groups()
                assert topic.split("/")[2] == field, series  # an axis's force on that axis
                topics.add(topic)
    return topics, curves


@pytest.mark.parametrize(
    "read", [foxglove_topics, plotjuggler_topics], ids=["Foxglove", "PlotJuggler"]
)
def test_a_layout_shows_forces_errors_and_std_per_axis(read):
    _, plots = read()
    titles = " ".join(plots)
    for axis in contract.AXES:
        for what in ("forces", "error", "std"):
            assert re.search(rf"\b{axis}: [^,]*{what}", titles), (axis, what, titles)
    assert all(plots.values())  # no empty plot


@pytest.mark.parametrize(
    "read", [foxglove_topics, plotjuggler_topics], ids=["Foxglove", "PlotJuggler"]
)
def test_a_layout_names_the_topics_rfsea_replay_writes(read, replayed_topics):
    topics, _ = read()
    assert topics - LIVE_ONLY <= replayed_topics, topics - LIVE_ONLY - replayed_topics
    assert LIVE_ONLY <= topics  # the live-only ones are the contract's own names
    for axis in contract.AXES:
        for topic in (
            contract.load_cell_topic(axis),
            contract.spring_force_topic(axis),
            contract.external_force_topic(axis),
        ):
            assert topic in topics and topic in replayed_topics, topic


def test_setup_py_installs_the_layouts():
    setup = (REPO / "setup.py").read_text(encoding="utf-8")
    assert '(f"share/{PACKAGE}/layouts", glob("layouts/*"))' in setup
