"""The main job (flexlink demo) end to end through the ROS graph, in its short mode.

Run twice into the same folder (the second run replaces the first, which is kept as
<out>.previous; the first without the experiment step, which its clear diagnosis does not
need, and without the animation, which only the second run's report is checked for; the
second with the experiment step forced: --experiment always); the report is then loaded in a
real headless browser (Debian's Chromium): every image must load and every table must have
rows. A folder that is not the job's own output is refused:
test_cli_inputs.py::test_demo_refuses_a_folder_that_is_not_its_own.
"""
from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: the demo's output, shared with the browser test when both run in one session
_RUNS: dict[str, Path] = {}


def _demo(spawn, out: Path, domain: int, *extra: str):
    proc = spawn([sys.executable, "-m", "flexlink_ros.cli.main", "demo", "--quick", "--out",
                  str(out), "--domain-id", str(domain), *extra])
    rc = proc.wait(timeout=300)
    assert rc == 0, spawn.output(proc)
    return proc


def test_main_job_runs_twice_every_step_and_reports_it(tmp_path, spawn, ros_env,
                                                       ros_domain_id):
    out = tmp_path / "demo"
    _demo(spawn, out, ros_domain_id, "--no-animation")
    (out / "report.html").rename(out / "report_run1.html")  # to tell the runs apart below
    # the second run with the experiment step forced (auto: the quick diagnosis is clear)
    second = _demo(spawn, out, ros_domain_id, "--experiment", "always")
    previous = tmp_path / "demo.previous"
    assert (previous / "report_run1.html").is_file()  # the first run kept, not destroyed
    assert not (out / "report_run1.html").exists()
    first = json.loads((previous / "summary.json").read_text())
    assert first["experiment"]["ran"] is False and "identified" in first["experiment"]["reason"]
    assert [s["ok"] for s in first["steps"]] == [True] * 6 and len(first["bags"]) == 3
    run1_html = (previous / "report_run1.html").read_text()
    assert "<h2>Experiment design: not run</h2>" in run1_html
    # --no-animation: no GIF written or shown, every other figure still there
    assert not (previous / "slews.gif").exists() and "slews.gif" not in run1_html
    assert 'src="design_high_fidelity.png"' in run1_html
    stdout = second.stdout_path.read_text()
    assert f"previous run moved to {previous}" in stdout
    assert re.search(r"open it: xdg-open \S+report\.html", stdout.splitlines()[-1])
    _RUNS["out"] = out

    summary = json.loads((out / "summary.json").read_text())
    assert [s["ok"] for s in summary["steps"]] == [True] * 7
    # the paper's figures, recovered through the graph and the bags
    assert summary["step_fit"]["wn"] == pytest.approx(4.147, rel=0.02)
    assert summary["step_fit"]["zeta"] == pytest.approx(0.145, rel=0.05)
    assert summary["diagnosis"]["verdict"] == "missing_physics"
    assert "coulomb_friction" in summary["diagnosis"]["effects"]
    hf, so = summary["high_fidelity_design"], summary["second_order_design"]
    assert abs(hf["final_error_rad"]) <= hf["stiction_band_rad"]
    assert hf["residual_tip_true_m"] < so["residual_tip_true_m"]
    assert len(summary["bags"]) == 4 and all((out / "bags").iterdir())
    # the experiment step: designed through the service, played, recorded, re-diagnosed
    ex = summary["experiment"]
    assert ex["ran"] and ex["criterion"] == "discrimination"
    assert ex["bag"].endswith("04_experiment") and ex["bag"] in summary["bags"]
    assert ex["design"]["feasible"] and ex["design"]["criterion"] >= max(
        c["criterion"] for c in ex["comparisons"].values() if c["feasible"])
    assert ex["before"]["bags"] == ["01_step", "02_second_order_design"]
    assert ex["after"]["bags"][-1] == "04_experiment" and len(ex["after"]["bags"]) == 4
    assert "coulomb_friction" in ex["after"]["effects"]
    assert (out / "diagnosis_after_experiment" / "report.json").is_file()
    design = json.loads((out / "models" / "design_experiment.json").read_text())
    assert design["model"] == "experiment" and len(design["theta_c"]) == 201   # 4 s at 50 Hz

    html = (out / "report.html").read_text()
    # the story in the order it ran: every step with its status and time
    rows = re.findall(r"<tr><td>(\d)</td><td>[^<]+</td><td>ok</td><td>[\d.]+ s</td></tr>", html)
    assert rows == ["1", "2", "3", "4", "5", "6", "7"]
    headings = re.findall(r"<h2>(.*?)</h2>", html)
    order = ["Steps", "The paper's figures vs this run", "Step 2.", "Step 3.", "Step 4.",
             "Step 5.", "Experiment design: discrimination", "The two designs compared",
             "Bags and files"]
    found = [next(i for i, h in enumerate(headings) if h.startswith(o)) for o in order]
    assert found == sorted(found), headings
    assert "<h3>Held-out prediction</h3>" in html
    assert " rad" not in re.sub(r"rad/s", "", html)  # deg, mm, N m and percent on the page
    for name in ("step.png", "design_second_order.png", "design_high_fidelity.png",
                 "diagnosis.png", "robustness.png", "predicted.png", "slews.gif",
                 "experiment.png"):
        assert f'src="{name}"' in html
        assert (out / name).stat().st_size > 10_000, name
    from PIL import Image
    with Image.open(out / "slews.gif") as gif:
        assert gif.n_frames > 20
    figs = summary["report_figures"]
    # after the second-order slew friction holds the hub: the link rings at its clamped
    # frequency (10.4 rad/s, 1.66 Hz), not at the loop's flexible mode (2.0 Hz)
    assert figs["clamped_link_hz"] == pytest.approx(10.42 / (2 * math.pi), abs=0.02)
    assert figs["second_order"]["tip_spectrum_peak_hz"] == pytest.approx(
        figs["clamped_link_hz"], abs=0.15)
    assert "the clamped link's frequency" in html
    assert "What differs is the link" in html

    diag = (out / "diagnosis" / "report.html").read_text()
    assert "nominal_friction_free.yaml" in diag  # the nominal actually used is named
    assert "02_second_order_design" in diag and "[rad]" not in diag and "[m]" not in diag
    assert (out / "diagnosis" / "report.json").is_file()
    assert math.isfinite(summary["wall_time_s"])


# ------------------------------------------------------------------------------------------
# the report in a real browser
# ------------------------------------------------------------------------------------------
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync"]

# Runs in the page once everything (images included) has loaded; the result goes into an
# attribute that --dump-dom prints.
CHECK_SCRIPT = """<script>
window.addEventListener('load', function () {
  var imgs = Array.prototype.map.call(document.images, function (i) {
    return {src: i.getAttribute('src').slice(0, 60), ok: i.complete && i.naturalWidth > 0,
            width: i.naturalWidth};
  });
  var tables = Array.prototype.map.call(document.querySelectorAll('table'), function (t) {
    return t.querySelectorAll('tr td').length > 0 ? t.querySelectorAll('tr').length - 1 : 0;
  });
  document.documentElement.setAttribute('data-check',
      btoa(JSON.stringify({images: imgs, tables: tables})));
});
</script>"""


def _chromium() -> str:
    """Path of Debian's Chromium; installed with apt-get when missing and possible, else skip."""
    for cand in ("/usr/bin/chromium", shutil.which("chromium") or ""):
        if cand and os.access(cand, os.X_OK):
            return cand
    if os.geteuid() != 0 or not shutil.which("apt-get"):
        pytest.skip("chromium is not installed and this test cannot install it (needs root "
                    "and apt-get): apt-get install chromium")
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for argv in (["apt-get", "update"],
                 ["apt-get", "install", "-y", "--no-install-recommends", "chromium"]):
        try:
            done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=900,
                                  stdin=subprocess.DEVNULL)
        except (OSError, subprocess.TimeoutExpired) as exc:
            pytest.skip(f"chromium is missing and `{' '.join(argv)}` failed: {exc}")
        if done.returncode != 0:
            tail = (done.stderr or done.stdout).strip().splitlines()[-1:] or ["?"]
            pytest.skip(f"chromium is missing and `{' '.join(argv)}` failed (apt not "
                        f"reachable?): {tail[0]}")
    if not os.access("/usr/bin/chromium", os.X_OK):
        pytest.skip("apt-get install chromium ran but /usr/bin/chromium is not there")
    return "/usr/bin/chromium"


def _load_in_browser(chromium: str, page: Path, profile: Path) -> dict:
    """Open ``page`` (a copy with CHECK_SCRIPT, beside the original) and return the check."""
    checked = page.with_name(f".browser_check_{page.name}")
    checked.write_text(page.read_text().replace("</body>", CHECK_SCRIPT + "</body>"))
    argv = [chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
            "--virtual-time-budget=10000", "--dump-dom", checked.as_uri()]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        dom, err = proc.communicate(timeout=120)
    finally:  # chromium's helpers live in its process group: stop and reap them all
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
        checked.unlink(missing_ok=True)
    m = re.search(rb'data-check="([A-Za-z0-9+/=]+)"', dom)
    assert m, f"the check script did not run; chromium said: {err.decode()[-2000:]}"
    import base64
    return json.loads(base64.b64decode(m.group(1)))


def test_report_loads_in_a_headless_browser(tmp_path, spawn, ros_domain_id):
    chromium = _chromium()
    out = _RUNS.get("out")
    if out is None or not (out / "report.html").is_file():  # run alone: make a small report
        out = tmp_path / "demo"
        _demo(spawn, out, ros_domain_id, "--experiment", "always")
    for page, min_images in ((out / "report.html", 7), (out / "diagnosis" / "report.html", 2),
                             (out / "diagnosis_after_experiment" / "report.html", 2)):
        result = _load_in_browser(chromium, page, tmp_path / f"profile_{page.parent.name}")
        images, tables = result["images"], result["tables"]
        assert len(images) >= min_images, (page, images)
        assert all(i["ok"] for i in images), (page, [i for i in images if not i["ok"]])
        assert tables and all(n > 0 for n in tables), (page, tables)


def test_main_job_experiment_by_detection_after_its_recordings(tmp_path, spawn,
                                                               ros_domain_id):
    """--experiment-criterion detection: the design scored jointly with the job's bags
    (experiment_prior_bags through the optimizer service), the report's candidates as
    families over the magnitude prior."""
    out = tmp_path / "demo"
    _demo(spawn, out, ros_domain_id, "--no-animation", "--experiment", "always",
          "--experiment-criterion", "detection")
    summary = json.loads((out / "summary.json").read_text())
    assert all(s["ok"] for s in summary["steps"])
    ex = summary["experiment"]
    assert ex["ran"] and ex["criterion"] == "detection"
    assert "--experiment-criterion detection" in ex["reason"]
    recorded = [Path(b).name for b in summary["bags"]]
    assert ex["prior_bags"] == recorded[:-1] and len(ex["prior_bags"]) == 3
    design = json.loads((out / "models" / "design_experiment.json").read_text())
    assert design["criterion_name"] == "detection" and design["prior_recordings"] == 3
    assert design["criterion"]["feasible"]
    assert set(design["criterion"]["detection_probability"]) == set(ex["hypotheses"][1:])
    assert ex["after"]["bags"][-1] == recorded[-1] and len(ex["after"]["bags"]) == 4
