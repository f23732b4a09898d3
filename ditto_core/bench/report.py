"""Aggregation of evaluation rows into the paper's tables, markdown with the paper's numbers beside, PNG plots."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["summarize", "write_markdown", "write_plots", "PAPER"]

# Paper Tables I and II (real data, GPU): RAFT = flow (our dis/raft), LoFTR = matcher (our xfeat/loftr).
PAPER: dict[str, dict[str, tuple[float, ...]]] = {
    "I_a": {"RAFT": (88.2, 5472, 0.56), "RAFT+CNOS": (77.7, 4821, 8.18), "LoFTR": (89.4, 65, 0.80),
            "LoFTR+CNOS": (72.8, 32, 8.29)},
    "I_b": {"RAFT": (56.4, 2308, 0.54), "RAFT+CNOS": (71.4, 2922, 7.99), "LoFTR": (79.4, 25, 0.75),
            "LoFTR+CNOS": (63.4, 14, 8.02)},
    "II": {"RAFT": (0.2243, 0.0401), "RAFT+CNOS": (0.2288, 0.0441), "LoFTR": (0.2226, 0.0387),
           "LoFTR+CNOS": (0.2417, 0.0437)},
}  # fmt: skip


def _paper_row(spec: str) -> str | None:
    name, _, det = spec.partition("+")
    base = {"dis": "RAFT", "raft": "RAFT", "xfeat": "LoFTR", "loftr": "LoFTR", "xfeat-lighterglue": "LoFTR"}.get(name)
    if base is None:
        return None
    return base + ("+CNOS" if det else "")


def _mean(xs: list[float]) -> float:
    return float(np.mean(xs)) if xs else float("nan")


def _med(xs: list[float]) -> float:
    return float(np.median(xs)) if xs else float("nan")


def summarize(rows: list[dict[str, Any]], cfg: Any) -> dict[str, Any]:
    """The tables as nested dicts (JSON-ready)."""
    by: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by[r["table"]].append(r)
    out: dict[str, Any] = {}

    t1a: dict[str, dict[str, Any]] = defaultdict(dict)
    groups: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in by["I_a"]:
        groups[(r["mode"], r["method"])].append(r)
    for (mode, spec), rs in groups.items():
        matched = [r for r in rs if r["matches"] > 0]
        n_match = sum(r["matches"] for r in rs)
        reach = [r for r in rs if "target_px" in r]
        t1a[mode][spec] = dict(
            rate=100 * _mean([r["rate"] for r in rs]), inliers=_mean([r["inliers"] for r in rs]),
            seconds=_mean([r["seconds"] for r in rs]), pairs=len(rs),
            min_inliers=float(np.percentile([r["inliers"] for r in rs], 5)),
            median_inliers=_med([r["inliers"] for r in rs]),
            # The mean above counts a pair without matches as 0 %; these two are the other readings.
            rate_matched=100 * _mean([r["rate"] for r in matched]), pairs_without_matches=len(rs) - len(matched),
            rate_pooled=100 * sum(r["inliers"] for r in rs) / n_match if n_match else float("nan"),
            pairs_1000=sum(r["inliers"] >= 1000 for r in rs),
            # Pairs whose target object mask has >= 1000 pixels: only those can reach 1000 inliers at all.
            pairs_reach_1000=sum(r["target_px"] >= 1000 for r in reach) if reach else None,
        )  # fmt: skip
    out["table_I_a"] = dict(t1a)

    t1b: dict[str, dict[str, Any]] = defaultdict(dict)
    groups = defaultdict(list)
    for r in by["I_b"]:
        groups[(r["kind"], r["method"])].append(r)
    for (kind, spec), rs in groups.items():
        errs = [r for r in rs if "rot_err" in r]
        t1b[kind][spec] = dict(
            rate=100 * _mean([r["rate"] for r in rs]), inliers=_mean([r["inliers"] for r in rs]),
            seconds=_mean([r["seconds"] for r in rs]), pairs=len(rs),
            fit_failures=sum(not r["fit_ok"] for r in rs),
            rot_err_median=_med([r["rot_err"] for r in errs]), trans_err_median=_med([r["trans_err"] for r in errs]),
        )  # fmt: skip
    out["table_I_b"] = dict(t1b)

    t2: dict[str, dict[str, Any]] = defaultdict(dict)
    groups = defaultdict(list)
    for r in by["II"]:
        groups[(r["extract"], r["method"])].append(r)
    for (x, spec), rs in groups.items():
        ok = [r for r in rs if r.get("ok")]
        t2[x][spec] = dict(rot=_mean([r["rot"] for r in ok]), trans=_mean([r["trans"] for r in ok]),
                           pairs=len(rs), failures=len(rs) - len(ok))  # fmt: skip
    out["table_II"] = dict(t2)

    ge: dict[str, dict[str, Any]] = defaultdict(dict)
    groups = defaultdict(list)
    for r in by["gt_extract"]:
        groups[(r["method"], r["task"])].append(r)
    for (spec, task), rs in groups.items():
        last: dict[str, dict[str, Any]] = {}
        for r in rs:
            if r["episode"] not in last or r["step"] > last[r["episode"]]["step"]:
                last[r["episode"]] = r
        ge[spec][task] = dict(
            rot_step_median=_med([r["rot_step"] for r in rs]), trans_step_median=_med([r["trans_step"] for r in rs]),
            rot_chain_final_median=_med([r["rot_chain"] for r in last.values()]),
            trans_chain_final_median=_med([r["trans_chain"] for r in last.values()]), steps=len(rs),
        )  # fmt: skip
    for per in ge.values():
        per["ALL"] = {k: _med([v[k] for t, v in per.items() if t != "ALL"]) for k in next(iter(per.values()))}
    out["gt_extraction"] = dict(ge)

    gw: dict[str, dict[str, Any]] = defaultdict(dict)
    groups = defaultdict(list)
    for r in by["gt_warp"]:
        groups[(f"{r['extract']}|{r['method']}", r["task"])].append(r)
    for (key, task), rs in groups.items():
        gw[key][task] = {k: _med([r[k] for r in rs]) for k in ("rot_start", "trans_start", "rot_end", "trans_end")}
        gw[key][task]["pairs"] = len(rs)
        gw[key][task]["end_within_target_pct"] = 100 * _mean(
            [float(r["rot_end"] <= 0.05 and r["trans_end"] <= 0.01) for r in rs]
        )
    for per in gw.values():
        tasks = {t: v for t, v in per.items() if t != "ALL"}
        per["ALL"] = {
            k: _med([v[k] for v in tasks.values()]) for k in ("rot_start", "trans_start", "rot_end", "trans_end")
        }
        per["ALL"]["tasks_meeting_target"] = sum(
            v["rot_end"] <= 0.05 and v["trans_end"] <= 0.01 for v in tasks.values()
        )
        per["ALL"]["tasks"] = len(tasks)
    out["gt_warp"] = dict(gw)

    tr: dict[str, dict[str, Any]] = defaultdict(dict)
    groups = defaultdict(list)
    for r in by["I_b"]:
        if "rot_err" in r:
            groups[(f"{r['method']}|{r['kind']}", r["task"])].append(r)
    for (key, task), rs in groups.items():
        tr[key][task] = dict(rot=_med([r["rot_err"] for r in rs]), trans=_med([r["trans_err"] for r in rs]))
    out["gt_transform"] = dict(tr)

    ex = [r for r in by["extract"]]
    out["extraction"] = {
        spec: dict(
            seconds_median=_med([r["seconds"] for r in ex if r["method"] == spec and r.get("ok")]),
            failures=sum(1 for r in ex if r["method"] == spec and not r.get("ok")),
            weak_steps=int(sum(r.get("weak_steps", 0) for r in ex if r["method"] == spec)),
            episodes=sum(1 for r in ex if r["method"] == spec),
        )
        for spec in sorted({r["method"] for r in ex})
    }
    return out


def _f(x: float, nd: int = 3) -> str:
    return "n/a" if x is None or not np.isfinite(x) else f"{x:.{nd}f}"


def _table(header: list[str], body: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    return lines + [""]


def _paper_text(table: str, spec: str) -> str:
    key = _paper_row(spec)
    p = PAPER[table].get(key or "")
    return f"{key}: " + " / ".join(str(x) for x in p) if p else ""


_MODES = {
    "full": "whole images (the paper's protocol)",
    "pipeline": "crop + fill outside the masks (as extraction runs it)",
}


def write_markdown(path: Path, summary: dict[str, Any], meta: dict[str, Any]) -> Path:
    """The tables as markdown, with the paper's numbers beside."""
    L: list[str] = [
        f"# DITTO-Sim evaluation of `{meta['data_dir']}`",
        "",
        f"Evaluation time: {meta['seconds']:.0f} s.",
        "",
    ]
    for mode, per in summary["table_I_a"].items():
        L += [f"## Table I(a): within a demonstration, {_MODES.get(mode, mode)}", ""]
        head = [
            "method",
            "inlier rate [%]",
            "inliers [N]",
            "median inliers",
            "5th pct. inliers",
            "runtime [s]",
            "pairs",
            "paper (% / N / s)",
        ]
        body = [
            [spec, _f(v["rate"], 1), _f(v["inliers"], 0), _f(v.get("median_inliers", float("nan")), 0),
             _f(v["min_inliers"], 0), _f(v["seconds"], 3), str(v["pairs"]), _paper_text("I_a", spec)]
            for spec, v in per.items()
        ]  # fmt: skip
        L += _table(head, body)
        head = ["method", "rate, pairs with matches [%]", "pairs without matches", "pooled rate [%]",
                "pairs >= 1000 inliers", "pairs whose target mask >= 1000 px"]  # fmt: skip
        body = [
            [spec, _f(v.get("rate_matched", float("nan")), 1), str(v.get("pairs_without_matches", "n/a")),
             _f(v.get("rate_pooled", float("nan")), 2), str(v.get("pairs_1000", "n/a")),
             str(v.get("pairs_reach_1000", "n/a"))]
            for spec, v in per.items()
        ]  # fmt: skip
        L += ["The rate above is the mean over pairs, a pair without matches counting as 0 %:", ""]
        L += _table(head, body)
    for kind, per in summary["table_I_b"].items():
        L += [f"## Table I(b): between the start frames of two demonstrations ({kind})", ""]
        head = ["method", "inlier rate [%]", "inliers [N]", "runtime [s]", "pairs", "fit failures",
                "GT rot. err. [rad]", "GT trans. err. [m]", "paper (% / N / s)"]  # fmt: skip
        body = [
            [spec, _f(v["rate"], 1), _f(v["inliers"], 0), _f(v["seconds"], 3), str(v["pairs"]),
             str(v["fit_failures"]), _f(v["rot_err_median"]), _f(v["trans_err_median"], 4),
             _paper_text("I_b", spec) if kind == "object" else ""]
            for spec, v in per.items()
        ]  # fmt: skip
        L += _table(head, body)
    for x, per in summary["table_II"].items():
        L += [f"## Table II: relative trajectory pose errors vs. pseudo-GT (extraction: {x})", ""]
        head = ["method", "rot. [rad]", "trans. [m]", "pairs", "failures", "paper (rot / trans)"]
        body = [
            [spec, _f(v["rot"], 4), _f(v["trans"], 4), str(v["pairs"]), str(v["failures"]), _paper_text("II", spec)]
            for spec, v in per.items()
        ]
        L += _table(head, body)
    for spec, per in summary["gt_extraction"].items():
        L += [f"## True GT: extraction error ({spec}), medians", ""]
        head = ["task", "per-step rot. [rad]", "per-step trans. [m]", "chained final rot. [rad]",
                "chained final trans. [m]"]  # fmt: skip
        body = [
            [task, _f(v["rot_step_median"], 4), _f(v["trans_step_median"], 4), _f(v["rot_chain_final_median"], 4),
             _f(v["trans_chain_final_median"], 4)]
            for task, v in per.items()
        ]  # fmt: skip
        L += _table(head, body)
    for key, per in summary["gt_warp"].items():
        x, spec = key.split("|")
        a = per.get("ALL", {})
        L += [f"## True GT: warped trajectory ({spec}, extraction {x}), medians over pairs", ""]
        L += [f"Tasks whose median end error is within 0.05 rad / 1 cm: {a.get('tasks_meeting_target')} of "
              f"{a.get('tasks')}.", ""]  # fmt: skip
        head = [
            "task",
            "start rot. [rad]",
            "start trans. [m]",
            "end rot. [rad]",
            "end trans. [m]",
            "pairs in target [%]",
        ]
        body = [
            [task, _f(v["rot_start"]), _f(v["trans_start"], 4), _f(v["rot_end"]), _f(v["trans_end"], 4),
             _f(v.get("end_within_target_pct", float("nan")), 0)]
            for task, v in per.items()
        ]  # fmt: skip
        L += _table(head, body)
    if summary.get("extraction"):
        L += ["## Extraction runtime", ""]
        head = ["method", "median seconds per demo", "failures", "weak steps", "demos"]
        body = [
            [spec, _f(v["seconds_median"], 2), str(v["failures"]), str(v["weak_steps"]), str(v["episodes"])]
            for spec, v in summary["extraction"].items()
        ]
        L += _table(head, body)
    path.write_text("\n".join(L))
    return path


def write_plots(out: Path, rows: list[dict[str, Any]], cfg: Any) -> list[Path]:
    """Box plots of the error distributions (PNG, matplotlib Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths: list[Path] = []

    def box(name: str, data: dict[str, list[float]], ylabel: str, title: str) -> None:
        data = {k: v for k, v in data.items() if v}
        if not data:
            return
        fig, ax = plt.subplots(figsize=(max(4, 1.2 * len(data)), 3.2))
        ax.boxplot(list(data.values()), showfliers=False)
        ax.set_xticks(range(1, len(data) + 1), list(data.keys()), rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=9)
        fig.tight_layout()
        p = out / name
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    d: dict[str, list[float]] = defaultdict(list)
    for r in rows:
        if r["table"] == "I_a":
            d[f"{r['method']} ({r['mode']})"].append(100 * r["rate"])
    box("table_I_a_rate.png", d, "inlier rate [%]", "Table I(a): within-demo segmentation inlier rate")
    d = defaultdict(list)
    for r in rows:
        if r["table"] == "I_b" and r["kind"] == "object":
            d[r["method"]].append(100 * r["rate"])
    box("table_I_b_rate.png", d, "inlier rate [%]", "Table I(b): between-demo segmentation inlier rate")
    for key, label in (("rot", "rotation [rad]"), ("trans", "translation [m]")):
        d = defaultdict(list)
        for r in rows:
            if r["table"] == "II" and r.get("ok"):
                d[r["method"]].append(r[key])
        box(f"table_II_{key}.png", d, label, f"Table II: relative pose error vs pseudo-GT, {label}")
    for key, label in (("rot_end", "end rotation error [rad]"), ("trans_end", "end translation error [m]")):
        d = defaultdict(list)
        for r in rows:
            if r["table"] == "gt_warp":
                d[f"{r['task']}"].append(r[key])
        box(f"gt_warp_{key}.png", d, label, f"True GT: warped end pose, all methods, {label}")
    return paths
