"""Straight-line Python for the plant's accelerations and RK4 step, specialised to one plant.

The equations are those of plant.py's docstring. For N modes and the effects that are on, the
sums over modes are written out term by term and switched-off effects leave no code, so one
RK4 step of the hot path runs without loops, lists or attribute look-ups (pure-Python speed is
what limits the plant). :func:`generate` returns the source and the compiled functions
``acc(thm, th, q.., wm, w, v.., tm, c, d) -> (thm'', th'', q''..)`` and
``rk4(x, t1, t2, t3, c, d, h) -> x_new`` (x a tuple, t1..t3 the motor torque at 0, h/2, h).
"""
from __future__ import annotations

import math
import re

import numpy as np


def _sum(terms: list[str]) -> str:
    return " + ".join(terms) if terms else "0.0"


def generate(k: dict) -> tuple[str, dict]:
    """Source and namespace of acc and rk4 for the coefficients ``k`` (see plant.py)."""
    n = k["n"]
    R = range(n)
    ns = {"sin": math.sin, "cos": math.cos, "exp": math.exp}
    for i in R:
        ns[f"M{i}"], ns[f"K{i}"], ns[f"C{i}"] = k["M"][i], k["K"][i], k["C"][i]
        ns[f"m{i}"], ns[f"s{i}"] = k["m"][i], k["s"][i]
        ns[f"mM{i}"], ns[f"iM{i}"] = k["m"][i] / k["M"][i], 1.0 / k["M"][i]
        for j in R:
            ns[f"Kc{i}{j}"], ns[f"G{i}{j}"] = k["Kc"][i][j], k["G"][i][j]
    for name in ("Jh", "schur", "gp", "S0", "A", "nc", "ph", "er", "nr", "bv", "Fc", "dF",
                 "ivs", "ex", "km", "cm", "b", "iJr"):
        ns[name] = k[name]
    ns["ivs2"] = k["ivs"] ** 2
    q = [f"q{i}" for i in R]
    v = [f"v{i}" for i in R]
    args = ", ".join(["thm", "th"] + q + ["wm", "w"] + v + ["tm", "c", "d"])
    L = [f"def acc({args}):"]
    for i in R:
        L.append(f"    F{i} = -C{i} * v{i} - K{i} * q{i}")
    L.append("    m11 = Jh")
    L.append("    T = 0.0")
    if k["kc_on"]:
        for i in R:
            L.append(f"    Kq{i} = {_sum([f'Kc{i}{j} * q{j}' for j in R])}")
        L.append("    w2 = w * w")
        for i in R:
            L.append(f"    F{i} -= w2 * Kq{i}")
        if k["lag"]:
            L.append(f"    m11 -= {_sum([f'q{i} * Kq{i}' for i in R])}")
            L.append(f"    T += 2.0 * w * ({_sum([f'Kq{i} * v{i}' for i in R])})")
    if k["gp"]:
        L.append("    st = sin(th)")
        L.append("    ct = cos(th)")
        for i in R:
            L.append(f"    Gq{i} = {_sum([f'G{i}{j} * q{j}' for j in R])}")
        L.append(f"    T -= gp * ((S0 + {_sum([f'q{i} * Gq{i}' for i in R])}) * st"
                 f" + ({_sum([f's{i} * q{i}' for i in R])}) * ct)")
        for i in R:
            L.append(f"    F{i} -= gp * (s{i} * st - 2.0 * Gq{i} * ct)")
    L.append("    te = tm")
    if k["er"]:
        L.append("    te = tm * (1.0 + er * sin(nr * thm))")
    if k["A"]:
        L.append("    te -= A * sin(nc * thm + ph)")
    body_rate = "w" if k["rigid"] else "wm"
    if k["dF"]:
        if k["ex"] == 2.0:
            strib = f"dF * exp(-{body_rate} * {body_rate} * ivs2)"
        else:
            strib = f"dF * exp(-abs({body_rate} * ivs) ** ex)"
        fric = f"bv * {body_rate} + d * (Fc + {strib})"
    else:
        fric = f"bv * {body_rate} + d * Fc"
    inv = f"(T - ({_sum([f'mM{i} * F{i}' for i in R])})) / (m11 - schur)"
    if k["rigid"]:
        L.append("    if d == 0:")
        L.append("        aa = 0.0")
        L.append("    else:")
        L.append("        if d == 2:")
        L.append("            T += te - bv * w")
        L.append("        else:")
        L.append(f"            T += te - ({fric})")
        L.append(f"        aa = {inv}")
        L.append("    am = aa")
    else:
        L.append("    tg = km * (thm - th - c * b) + cm * (wm - w) if c else 0.0")
        L.append("    T += tg")
        L.append("    if d == 0:")
        L.append("        am = 0.0")
        L.append("    elif d == 2:")
        L.append("        am = (te - bv * wm - tg) * iJr")
        L.append("    else:")
        L.append(f"        am = (te - ({fric}) - tg) * iJr")
        L.append(f"    aa = {inv}")
    for i in R:
        L.append(f"    bq{i} = (F{i} - m{i} * aa) * iM{i}")
    body = L[1:]
    outputs = ["am", "aa"] + [f"bq{i}" for i in R]
    L.append(f"    return ({', '.join(outputs)})")
    local = (["thm", "th", "wm", "w", "tm", "m11", "T", "w2", "st", "ct", "te", "tg"] + outputs
             + [f"{p}{i}" for p in ("q", "v", "F", "Kq", "Gq") for i in R])
    local_re = re.compile(r"\b(" + "|".join(sorted(local, key=len, reverse=True)) + r")\b")

    def inline(inputs: list[str], sfx: str) -> list[str]:
        """The body of acc with its locals suffixed, after assigning its inputs."""
        names = ["thm", "th"] + q + ["wm", "w"] + v + ["tm"]
        out = [f"    {', '.join(nm + sfx for nm in names)} = {', '.join(inputs)}"]
        out += [local_re.sub(lambda mt: mt.group(1) + sfx, line) for line in body]
        return out
    # RK4 on (positions P, velocities V): P' = V, V' = acc(P, V), acc inlined four times
    P = ["thm", "th"] + q
    V = ["wm", "w"] + v
    L.append("")
    L.append("def rk4(x, t1, t2, t3, c, d, h):")
    L.append(f"    {', '.join(f'{n}_0' for n in P + V)}, = x")
    L.append("    hh = 0.5 * h")
    P0 = [f"{n}_0" for n in P]
    V0 = [f"{n}_0" for n in V]
    L += inline(P0 + V0 + ["t1"], "_1")
    A1 = [f"{o}_1" for o in outputs]
    V2 = [f"({vv} + hh * {a})" for vv, a in zip(V0, A1)]
    P2 = [f"({p} + hh * {vv})" for p, vv in zip(P0, V0)]
    L.append(f"    {', '.join(f'{n}_2v' for n in V)} = {', '.join(V2)}")
    V2n = [f"{n}_2v" for n in V]
    L += inline(P2 + V2n + ["t2"], "_2")
    A2 = [f"{o}_2" for o in outputs]
    V3 = [f"({vv} + hh * {a})" for vv, a in zip(V0, A2)]
    P3 = [f"({p} + hh * {vv})" for p, vv in zip(P0, V2n)]
    L.append(f"    {', '.join(f'{n}_3v' for n in V)} = {', '.join(V3)}")
    V3n = [f"{n}_3v" for n in V]
    L += inline(P3 + V3n + ["t2"], "_3")
    A3 = [f"{o}_3" for o in outputs]
    V4 = [f"({vv} + h * {a})" for vv, a in zip(V0, A3)]
    P4 = [f"({p} + h * {vv})" for p, vv in zip(P0, V3n)]
    L.append(f"    {', '.join(f'{n}_4v' for n in V)} = {', '.join(V4)}")
    V4n = [f"{n}_4v" for n in V]
    L += inline(P4 + V4n + ["t3"], "_4")
    A4 = [f"{o}_4" for o in outputs]
    L.append("    h6 = h / 6.0")
    res = [f"{p} + h6 * ({a} + 2.0 * ({b} + {c_}) + {d_})"
           for p, a, b, c_, d_ in zip(P0, V0, V2n, V3n, V4n)]
    res += [f"{vv} + h6 * ({a} + 2.0 * ({b} + {c_}) + {d_})"
            for vv, a, b, c_, d_ in zip(V0, A1, A2, A3, A4)]
    L.append("    return (" + ",\n            ".join(res) + ")")
    src = "\n".join(L) + "\n"
    # the coefficients become literals (constants load faster than globals)
    lit = {name: f"({float(value)!r})" for name, value in ns.items()
           if isinstance(value, (int, float)) and not isinstance(value, bool)}
    pattern = re.compile(r"\b(" + "|".join(sorted(lit, key=len, reverse=True)) + r")\b")
    src = pattern.sub(lambda mt: lit[mt.group(1)], src)
    exec(compile(src, "<flexlink_ros.hardware generated dynamics>", "exec"), ns)
    return src, ns


def _dot(row, names) -> str:
    terms = [f"{float(c)!r} * {nm}" for c, nm in zip(row, names) if c != 0.0]
    return " + ".join(terms) if terms else "0.0"


def generate_lawson(mats: tuple, m: int, lag: bool, acc) -> tuple[str, object]:
    """Straight-line Lawson RK4 step (exponential.py) for one hybrid mode and one step length.

    ``mats`` = (E, E2, El, E2l, Al, Gl, P1, P2) as in LawsonStepper._exps; every matrix entry
    becomes a literal, zeros drop out. Returns the source and ``step(x, i0, u, c, d, dd)``.
    """
    E, E2, El, E2l, Al, Gl, P1, P2 = (np.asarray(a) for a in mats)
    s = E.shape[0]
    m2 = 2 * m
    nl = s - m                     # lower part: velocities (and the motor torque)
    Y = [f"y{j}" for j in range(s)]
    W = ["u", "cc", "dd"]
    L = ["def step(x, i0, u, c, d, dd):"]
    L.append(f"    {', '.join(Y[:m2])}, = x")
    if lag:
        L.append(f"    y{m2} = i0")
    L.append("    cc = float(c)")
    for j in range(nl):
        L.append(f"    g{j} = {_dot(Gl[j], W)}")

    def N(prefix, names):
        tm = names[m2] if lag else "u"
        L.append(f"    {', '.join(f'a{prefix}_{j}' for j in range(m))}, = "
                 f"acc({', '.join(names[:m2])}, {tm}, c, d)")
        for j in range(m):
            L.append(f"    {prefix}{j} = a{prefix}_{j} - ({_dot(Al[j], names)}) - g{j}")
        if lag:
            L.append(f"    {prefix}{m} = 0.0")
        return [f"{prefix}{j}" for j in range(nl)]

    n1 = N("n1_", Y)
    for j in range(s):  # Ey = E y0 + p1
        L.append(f"    e{j} = {_dot(E[j], Y)} + {_dot(P1[j], W)}")
    for j in range(s):
        L.append(f"    z{j} = e{j} + 0.5 * h * ({_dot(El[j], n1)})")
    n2 = N("n2_", [f"z{j}" for j in range(s)])
    for j in range(s):
        L.append(f"    z{j} = e{j}" + (f" + 0.5 * h * {n2[j - m]}" if j >= m else ""))
    n3 = N("n3_", [f"z{j}" for j in range(s)])
    for j in range(s):  # EEy = E2 y0 + p2
        L.append(f"    f{j} = {_dot(E2[j], Y)} + {_dot(P2[j], W)}")
    for j in range(s):
        L.append(f"    z{j} = f{j} + h * ({_dot(El[j], n3)})")
    n4 = N("n4_", [f"z{j}" for j in range(s)])
    out = []
    for j in range(m2):
        e = (f"f{j} + h6 * ({_dot(E2l[j], n1)} + 2.0 * ({_dot(El[j], [f'({a} + {b})' for a, b in zip(n2, n3)])}))")
        if j >= m:
            e += f" + h6 * {n4[j - m]}"
        out.append(e)
    L.append("    return (" + ",\n            ".join(out) + ")")
    src = "\n".join(L) + "\n"
    return src


def compile_lawson(mats: tuple, m: int, lag: bool, acc, h: float):
    src = generate_lawson(mats, m, lag, acc)
    ns = {"acc": acc, "h": h, "h6": h / 6.0}
    exec(compile(src, "<flexlink_ros.hardware generated Lawson step>", "exec"), ns)
    return ns["step"]
