"""docs/figures/main_job_*.png: the plots of the main job's report (`make demo`).

    .venv/bin/python scripts/figures/main_job.py [--out DIR] [--domain-id N]

Runs `flexlink demo` (the whole ROS 2 graph in lockstep, loopback-only discovery) into a
temporary folder and copies every PNG of its report.html as main_job_<name>.png. The ROS
environment comes from the caller (`make figures` sets it); the graph gets a free
ROS_DOMAIN_ID unless --domain-id is given.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

DOCS_FIGURES = Path(__file__).resolve().parents[2] / "docs" / "figures"


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DOCS_FIGURES, help="folder for the PNGs")
    ap.add_argument("--domain-id", type=int, help="ROS_DOMAIN_ID of the demo's graph")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    flexlink = Path(sys.executable).with_name("flexlink")
    with tempfile.TemporaryDirectory(prefix="flexlink_main_job_") as tmp:
        job = Path(tmp) / "demo"
        cmd = [str(flexlink), "demo", "--out", str(job)]
        if args.domain_id is not None:
            cmd += ["--domain-id", str(args.domain_id)]
        rc = subprocess.call(cmd)
        if rc != 0:
            print(f"main_job.py: flexlink demo exited with {rc}", file=sys.stderr)
            return rc
        # the main report's own plots (the shallowest report.html; the diagnosis report
        # below it embeds its plots in its page)
        reports = sorted(job.rglob("report.html"), key=lambda p: len(p.parts))
        folder = reports[0].parent if reports else job
        pngs = sorted(folder.glob("*.png"))
        if not pngs:
            print("main_job.py: flexlink demo wrote no PNG beside its report.html", file=sys.stderr)
            return 1
        for p in pngs:
            dest = args.out / f"main_job_{p.name}"
            shutil.copyfile(p, dest)
            print(f"wrote {dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
