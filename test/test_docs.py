"""The documentation keeps its promises: figures have scripts, the README is a guide, the
layouts and the SROS2 policy name the graph's real topics."""
from __future__ import annotations

import json
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
PAGES = [REPO / "README.md"] + sorted(DOCS.glob("*.md"))
IMAGE = re.compile(r"!\[[^\]]*\]\(([^)\s]+)\)")
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s#]+)(?:#[^)]*)?\)")


def _images(page: Path) -> list[Path]:
    return [(page.parent / m).resolve() for m in IMAGE.findall(page.read_text())
            if not m.startswith(("http://", "https://"))]


def test_every_figure_shown_exists_and_has_a_script_that_makes_it():
    scripts = {p.stem for p in (REPO / "scripts" / "figures").glob("*.py")
               if not p.stem.startswith("_")}
    shown = [(page, img) for page in PAGES for img in _images(page)]
    assert shown, "no figure found in the docs"
    for page, img in shown:
        rel = page.relative_to(REPO)
        assert img.exists(), f"{rel} shows {img.name}, which does not exist"
        assert img.parent == DOCS / "figures", f"{rel}: {img.name} is not in docs/figures/"
        makers = [s for s in scripts if img.name.startswith(s)]
        assert makers, (f"{rel} shows {img.name}, but no scripts/figures/<name>.py with "
                        f"{img.name} = <name>*.png makes it")


def test_every_png_in_docs_figures_comes_from_a_script():
    scripts = [p.stem for p in (REPO / "scripts" / "figures").glob("*.py")
               if not p.stem.startswith("_")]
    orphans = [f.name for f in (DOCS / "figures").glob("*.png")
               if not any(f.name.startswith(s) for s in scripts)]
    assert not orphans, f"no scripts/figures/<name>.py makes {orphans}"


def test_every_figure_script_says_how_to_run_it_and_names_its_output():
    for script in (REPO / "scripts" / "figures").glob("*.py"):
        if script.stem.startswith("_"):
            continue
        doc = script.read_text().split('"""')[1]
        assert f"docs/figures/{script.stem}" in doc, f"{script.name}: docstring names no output"
        assert f"scripts/figures/{script.name}" in doc, f"{script.name}: no run command"


def test_a_figure_script_writes_its_figure(tmp_path):
    rc = subprocess.run([sys.executable, str(REPO / "scripts" / "figures" / "tour.py"),
                         "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert rc.returncode == 0, rc.stderr
    assert (tmp_path / "tour.png").read_bytes()[:4] == b"\x89PNG"
    assert "high-fidelity design: final error" in rc.stdout


def test_readme_is_a_short_guide_with_the_two_commands_first():
    text = (REPO / "README.md").read_text()
    assert len(text.encode()) <= 12 * 1024, f"README.md is {len(text.encode())} bytes"
    first_screen = "\n".join(text.splitlines()[:40])
    for must in ("make demo", "make test", ".venv/bin/flexlink", ". .venv/bin/activate"):
        assert must in first_screen, f"{must!r} is not in the README's first 40 lines"
    for notebook in ("What we noticed", "tried:", "we fixed"):
        assert notebook not in text


def test_readme_layout_names_every_part_of_the_package():
    text = (REPO / "README.md").read_text()
    layout = text[text.index("## Repository layout"):]
    pkg = REPO / "flexlink_ros"
    parts = sorted(p.name + "/" for p in pkg.iterdir() if (p / "__init__.py").exists())
    parts += sorted(p.name for p in pkg.glob("*.py") if p.name != "__init__.py")
    missing = [p for p in parts if p not in layout]
    assert not missing, f"the README's layout section misses {missing}"


def test_docs_index_lists_every_page_and_links_resolve():
    index = (DOCS / "README.md").read_text()
    for page in DOCS.glob("*.md"):
        if page.name != "README.md":
            assert f"({page.name})" in index, f"docs/README.md does not list {page.name}"
    for page in PAGES:
        for target in LINK.findall(page.read_text()):
            if target.startswith(("http://", "https://", "mailto:")):
                continue
            path = (page.parent / target).resolve()
            # pages other helpers own may arrive in another branch; everything else must exist
            if path.parent == DOCS and path.suffix == ".md":
                continue
            assert path.exists(), f"{page.relative_to(REPO)} links {target}, which is missing"


def test_docs_hold_no_machine_paths():
    for page in PAGES:
        for n, line in enumerate(page.read_text().splitlines(), 1):
            for bad in ("/tmp/", "/root/", "/home/", "/work/"):
                assert bad not in line, f"{page.relative_to(REPO)}:{n}: machine path {bad}"


# -- the graph's topics, as the nodes name them -----------------------------------------------
@pytest.fixture(scope="module")
def topics():
    common = pytest.importorskip("flexlink_ros.nodes.common")
    ns = common.NAMESPACE
    return {"effort": f"{ns}/{common.EFFORT_COMMAND}", "joint_states": f"{ns}/{common.JOINT_STATES}",
            "command": f"{ns}/{common.COMMAND}", "state": f"{ns}/{common.PLANT_STATE}",
            "trajectory": f"{ns}/{common.TRAJECTORY}", "clock": common.CLOCK,
            "marker": f"{ns}/plant/link_shape"}


def _policy():
    root = ET.parse(REPO / "config" / "sros2_policy.xml").getroot()
    assert root.tag == "policy" and root.get("version") == "0.2.0"
    grants = {}
    for enclave in root.find("enclaves").findall("enclave"):
        path = enclave.get("path")
        assert path and path.startswith("/")
        for profile in enclave.find("profiles").findall("profile"):
            assert profile.get("ns") and profile.get("node")
            for rules in profile:
                assert rules.tag in ("topics", "services", "actions"), rules.tag
                kinds = {"topics": ("publish", "subscribe"), "services": ("reply", "request"),
                         "actions": ("call", "execute")}[rules.tag]
                assert set(rules.attrib) <= set(kinds) and rules.attrib, rules.attrib
                for kind, value in rules.attrib.items():
                    assert value in ("ALLOW", "DENY")
                    for obj in rules:
                        assert obj.tag == rules.tag[:-1] and obj.text.strip()
                        grants.setdefault((kind, value, obj.text.strip()), set()).add(path)
    return grants


def test_only_the_servo_may_publish_effort_commands(topics):
    grants = _policy()
    assert grants[("publish", "ALLOW", topics["effort"])] == {"/flexlink/servo"}
    # no wildcard grants publishing under the namespace
    wild = [t for (kind, value, t) in grants if kind == "publish" and value == "ALLOW" and "*" in t]
    assert not wild, wild
    assert grants[("publish", "ALLOW", topics["joint_states"])] == {"/flexlink/plant"}
    assert grants[("publish", "ALLOW", topics["clock"])] == {"/flexlink/plant"}
    assert grants[("publish", "ALLOW", topics["command"])] == {"/flexlink/player"}
    assert grants[("publish", "ALLOW", topics["trajectory"])] == {"/flexlink/optimizer"}
    assert "/flexlink/servo" in grants[("subscribe", "ALLOW", topics["joint_states"])]
    assert "/flexlink/plant" in grants[("subscribe", "ALLOW", topics["effort"])]
    assert "/flexlink/operator" in grants[("publish", "DENY", topics["effort"])]


def test_viewer_layouts_show_theta_theta_c_tip_torque_and_the_link(topics):
    fox = json.loads((REPO / "config" / "foxglove_layout.json").read_text())
    panels = fox["configById"]
    paths = [p["value"] for cfg in panels.values() for p in cfg.get("paths", [])]
    for want in (f"{topics['joint_states']}.position[0]", f"{topics['command']}.position[0]",
                 f"{topics['joint_states']}.position[1]", f"{topics['joint_states']}.effort[0]"):
        assert want in paths, want
    assert any(topics["marker"] in cfg.get("topics", {}) for k, cfg in panels.items()
               if k.startswith("3D"))

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    assert sorted(leaves(fox["layout"])) == sorted(panels)

    pj = ET.parse(REPO / "config" / "plotjuggler_layout.xml").getroot()
    curves = [c.get("name") for c in pj.iter("curve")]
    for want in (f"{topics['joint_states']}/hub/position", f"{topics['command']}/hub/position",
                 f"{topics['joint_states']}/tip/position", f"{topics['joint_states']}/hub/effort"):
        assert want in curves, want


def test_comparison_figure_draws_every_design_over_the_whole_run(tmp_path, monkeypatch):
    """compare.png: no machine path in the title, time on every time axis, the short-move ZV
    design drawn to the end like the others, one legend outside the panels."""
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from flexlink_ros.cli.shape import plot_comparison
    from flexlink_ros.optimization.compare import compare
    from flexlink_ros.params import load_params

    params = load_params(REPO / "config" / "testbed.yaml")
    comp = compare(params, rows=("zv", "high_fidelity"), errors=[-0.1, 0.0, 0.1])
    assert comp.designs[0].playback_series.t[-1] < comp.designs[1].playback_series.t[-1]
    kept = []
    monkeypatch.setattr(plt, "close", lambda fig=None: kept.append(fig))
    plot_comparison(comp, str(tmp_path / "compare.png"), params)
    fig = kept[0]
    ax_th, ax_err, ax_tip, ax_ins = fig.axes
    assert "/" not in ax_th.get_title()
    for ax in (ax_th, ax_err, ax_tip):
        assert ax.get_xlabel() == "t, s"
        ends = {round(float(line.get_xdata()[-1]), 6) for line in ax.get_lines()
                if len(line.get_xdata()) > 2}
        assert len(ends) == 1, f"traces end at different times: {ends}"
    assert not any(ax.get_legend() for ax in fig.axes) and fig.legends
    assert (tmp_path / "compare.png").read_bytes()[:4] == b"\x89PNG"


def test_iteration_figure_draws_no_fake_floor_for_exact_values(tmp_path, monkeypatch):
    """iterate.png: a free parameter that starts at the plant's value has 0 % error, which a log
    axis cannot show; it must not appear as a tiny error (the old 1e-6 % floor)."""
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import math

    import matplotlib.pyplot as plt
    import numpy as np

    from flexlink_ros.identification.iteration import SimulatedTestbed, iterate
    from flexlink_ros.identification.plots import plot_iteration
    from flexlink_ros.params import testbed_params

    truth = testbed_params().replace({"sensor.noise_theta": 2e-4, "sensor.noise_tip": 2e-4})
    start = truth.replace({"link.tip_mass": 0.0625})      # coulomb starts exactly right
    result = iterate(start, SimulatedTestbed(truth), free=["link.tip_mass", "actuator.coulomb"],
                     rounds=1, truth=truth)
    kept = []
    monkeypatch.setattr(plt, "close", lambda fig=None: kept.append(fig))
    plot_iteration(result, tmp_path / "iterate.png")
    ax = kept[0].axes[1]
    lines = {line.get_label(): line for line in ax.get_lines()
             if not line.get_label().startswith("_")}
    coulomb = np.asarray(lines["actuator.coulomb"].get_ydata(), dtype=float)
    assert math.isnan(coulomb[0]), "an exact value is drawn as a number on the log axis"
    assert np.all(coulomb[1:] > 0)
    finite = np.concatenate([np.asarray(line.get_ydata(), dtype=float) for line in lines.values()])
    assert np.nanmin(finite) > 1e-5, "a floor value is drawn as data"
    marks = [line for line in ax.get_lines() if line.get_marker() == "v"]
    assert marks and list(marks[0].get_xdata()) == [0]
