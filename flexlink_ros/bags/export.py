"""CSV export: one row per servo tick of a Recording, or one row per message of a topic."""
from __future__ import annotations

import csv
import io
import json
import sys
from pathlib import Path

import numpy as np

from ..errors import BagError
from ..recording import Recording
from .reader import read_topics


def _open_out(out: str | Path):
    if str(out) == "-":
        return sys.stdout, False
    try:
        return open(out, "w", newline=""), True
    except OSError as exc:
        raise BagError(f"{out}: cannot write: {exc.strerror}") from None


def _num(x) -> str:
    x = float(x)
    return repr(x) if np.isfinite(x) else ""


def export_recording_csv(rec: Recording, out: str | Path) -> int:
    """Write ``t_s, theta_c_rad, theta_rad, theta_dot_rad_s, tau_Nm[, tip_m]``; returns rows.

    Values are written with full precision (repr), so reading the CSV back is exact.
    """
    columns = [("t_s", rec.t), ("theta_c_rad", rec.theta_c), ("theta_rad", rec.theta),
               ("theta_dot_rad_s", rec.theta_dot), ("tau_Nm", rec.tau)]
    if rec.tip is not None:
        columns.append(("tip_m", rec.tip))
    f, close = _open_out(out)
    try:
        w = csv.writer(f, lineterminator="\n")
        w.writerow([name for name, _ in columns])
        for k in range(len(rec.t)):
            w.writerow([_num(col[k]) for _, col in columns])
    finally:
        if close:
            f.close()
    return len(rec.t)


def _cell(value) -> str:
    if isinstance(value, (list, tuple)):
        if value and isinstance(value[0], dict):
            return json.dumps(value, default=lambda a: a.tolist() if hasattr(a, "tolist")
                              else str(a))
        return ";".join(str(v) for v in value)
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value)).lower()
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return _num(value)
    return str(value)


def export_topic_csv(bag, topic: str, out: str | Path) -> int:
    """One row per message of ``topic``: log_time_ns, publish_time_ns, sequence and every
    field (numeric sequences spread over ``field[i]`` columns; string lists joined by ';';
    sequences of messages as JSON). Returns the number of rows.

    The sequence column is the publisher's sequence number the recorder stored; it is left
    out when the bag has none (all 0, e.g. bags written offline by ``bag simulate``).
    """
    data = read_topics(bag, [topic])[topic]
    with_sequence = bool(np.any(data.sequence))
    header = ["log_time_ns", "publish_time_ns"] + (["sequence"] if with_sequence else [])
    cols = []
    for key, col in data.fields.items():
        if isinstance(col, np.ndarray) and col.ndim == 2:
            header += [f"{key}[{i}]" for i in range(col.shape[1])]
        else:
            header.append(key)
        cols.append(col)
    f, close = _open_out(out)
    try:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        for i in range(data.count):
            row = [str(int(data.log_time[i])), str(int(data.publish_time[i]))]
            if with_sequence:
                row.append(str(int(data.sequence[i])))
            for col in cols:
                if isinstance(col, np.ndarray) and col.ndim == 2:
                    row += [_num(v) for v in col[i]]
                else:
                    row.append(_cell(col[i]))
            w.writerow(row)
    finally:
        if close:
            f.close()
    return data.count


def read_recording_csv(path: str | Path, name: str | None = None, rate: float = 50.0) -> Recording:
    """Read back a CSV written by :func:`export_recording_csv`."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise BagError(f"{path}: cannot read: {exc.strerror}") from None
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        raise BagError(f"{path}: empty CSV")
    head = rows[0]
    need = ["t_s", "theta_c_rad", "theta_rad", "theta_dot_rad_s", "tau_Nm"]
    missing = [h for h in need if h not in head]
    if missing:
        raise BagError(f"{path}: columns {', '.join(missing)} missing")
    arr = np.array([[float(x) if x else np.nan for x in r] for r in rows[1:]], dtype=float)
    col = {h: arr[:, i] for i, h in enumerate(head)}
    return Recording(name=name or str(path), t=col["t_s"], theta_c=col["theta_c_rad"],
                     theta=col["theta_rad"], theta_dot=col["theta_dot_rad_s"],
                     tau=col["tau_Nm"], tip=col.get("tip_m"), rate=rate)
