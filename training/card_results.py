"""Collects the `esfp eval` reports behind the model card into its `results` section and checks the targets.

Usage: card_results.py --results DIR [--baseline DIR] --out extra.json

DIR holds the reports `esfp eval` runs wrote (NAME.json, NAME.cmd with the command line):
a_test_complex, a_test_blazepose (a: Bandai test performers), b_cmu_complex, b_cmu_blazepose, b_demo_complex,
b_demo_blazepose (b: cross-skeleton), c_video (c: real video, no ground truth), d_prior_test_complex (d: the linear
prior alone), v_validation_* (the calibration's own runs). Coverage (e) is read from the (a) and (b) reports, or from
e_a_test_* where the covariance was measured again after its calibration changed. The targets are the ones the project set for
making an hpstm variant the default; each is reported with the numbers it compares, met or not.
"""

import argparse
import json
from pathlib import Path


def load(folder: Path, name: str):
    path = folder / f"{name}.json"
    if not path.is_file():
        return None
    command = folder / f"{name}.cmd"
    return {"command": command.read_text().strip() if command.is_file() else None,
            "report": json.loads(path.read_text())}


def row(report: dict, method: str) -> dict | None:
    return next((m for m in report["methods"] if m["name"] == method), None)


def ratio(a, b):
    return a / b if b else float("nan")


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", type=Path, required=True)
    parser.add_argument("--baseline", type=Path, help="the same reports for the previous model")
    parser.add_argument("--calibration", type=Path, help="JSON with the covariance calibration")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    names = ["a_test_complex", "a_test_blazepose", "b_cmu_complex", "b_cmu_blazepose", "b_demo_complex",
             "b_demo_blazepose", "c_video", "d_prior_test_complex", "d_prior_b_cmu_complex", "e_a_test_complex",
             "e_a_test_blazepose", "v_validation_complex", "v_validation_blazepose"]
    results = {n: r for n in names if (r := load(args.results, n)) is not None}
    checks = []

    def check(what: str, value: float, limit: str, ok: bool):
        checks.append({"target": what, "value": round(value, 4), "limit": limit, "met": bool(ok)})

    a = results.get("a_test_complex")
    rows = [row(a["report"], n) for n in ("hpstm", "savgol", "hpstm-k2", "one-euro", "clean")] if a else []
    if a and all(r is not None for r in rows):
        h, s, k2, e, clean = rows
    elif a:
        h, s = rows[0], rows[1]
    if a:
        check("(a) complex: hpstm/savgol MPJPE", ratio(h["mpjpe_mm"], s["mpjpe_mm"]), "<= 0.70",
              ratio(h["mpjpe_mm"], s["mpjpe_mm"]) <= 0.70)
        check("(a) complex: hpstm/savgol accel error", ratio(h["accel_error_mm"], s["accel_error_mm"]), "<= 0.35",
              ratio(h["accel_error_mm"], s["accel_error_mm"]) <= 0.35)
        check("(a) complex: hpstm/savgol bone std", ratio(h["bone_std_mm"], s["bone_std_mm"]), "<= 0.10",
              ratio(h["bone_std_mm"], s["bone_std_mm"]) <= 0.10)
    if a and all(r is not None for r in rows):
        r = ratio(h["mean_accel"], clean["mean_accel"])
        check("(a) complex: hpstm mean accel / clean's", r, "0.7-1.5", 0.7 <= r <= 1.5)
        check("(a) complex: hpstm-k2 MPJPE - one-euro's (mm)", k2["mpjpe_mm"] - e["mpjpe_mm"], "< 0",
              k2["mpjpe_mm"] < e["mpjpe_mm"])
        check("(a) complex: hpstm-k2 accel error - one-euro's", k2["accel_error_mm"] - e["accel_error_mm"], "< 0",
              k2["accel_error_mm"] < e["accel_error_mm"])
    for name in ("b_cmu_complex", "b_cmu_blazepose", "b_demo_complex", "b_demo_blazepose"):
        b = results.get(name)
        if b:
            h, s = row(b["report"], "hpstm"), row(b["report"], "savgol")
            r = ratio(h["mpjpe_mm"], s["mpjpe_mm"])
            check(f"(b) {name[2:]}: hpstm/savgol MPJPE", r, "<= 0.85", r <= 0.85)
    c = results.get("c_video")
    if c:
        for f in c["report"]["per_file"]:
            h, s, raw = (row(f, n) for n in ("hpstm", "savgol", "noisy"))
            short = Path(f["file"]).stem
            check(f"(c) {short}: hpstm bone std - savgol's (mm)", h["bone_std_mm"] - s["bone_std_mm"], "<= 0",
                  h["bone_std_mm"] <= s["bone_std_mm"])
            r = ratio(h["bone_std_mm"], raw["bone_std_mm"])
            check(f"(c) {short}: hpstm bone std / raw's", r, "<= 0.3", r <= 0.3)
            r = ratio(h["mean_accel"], s["mean_accel"])
            check(f"(c) {short}: hpstm mean accel / savgol's", r, "<= 1", r <= 1.0)
            d = h["raw_deviation_p95_mm"] - s["raw_deviation_p95_mm"]
            check(f"(c) {short}: hpstm raw-deviation p95 - savgol's (mm)", d, "<= 10", d <= 10.0)
    coverage = {}
    for name in ("a_test_complex", "a_test_blazepose", "b_cmu_complex", "b_cmu_blazepose", "b_demo_complex",
                 "b_demo_blazepose"):
        # e_NAME: a later run of the same set for the covariance alone (the calibrated smoother as committed;
        # the other columns of NAME do not depend on the covariance).
        source = f"e_{name}" if f"e_{name}" in results else name
        if source in results:
            coverage[name] = {m["name"]: m["covariance"] for m in results[source]["report"]["methods"]
                              if m.get("covariance")}
            h = coverage[name].get("hpstm")
            if h:
                check(f"(e) {name}: hpstm 2-sigma coverage", h["coverage_2sigma"], "0.64-0.84",
                      0.64 <= h["coverage_2sigma"] <= 0.84)
    ablation = {}
    for full, prior in (("a_test_complex", "d_prior_test_complex"), ("b_cmu_complex", "d_prior_b_cmu_complex")):
        if full in results and prior in results:
            ablation[full] = {"full_model_mpjpe_mm": row(results[full]["report"], "hpstm")["mpjpe_mm"],
                              "linear_prior_alone_mpjpe_mm": row(results[prior]["report"], "hpstm")["mpjpe_mm"],
                              "full_model_accel_error_mm": row(results[full]["report"], "hpstm")["accel_error_mm"],
                              "linear_prior_alone_accel_error_mm":
                                  row(results[prior]["report"], "hpstm")["accel_error_mm"]}
    extra = {"results": results, "targets": checks, "ablation": ablation, "coverage": coverage}
    if args.baseline:
        baseline = {}
        for n in names:
            r = load(args.baseline, n)
            if r is None:
                continue
            if n == "c_video":
                baseline[n] = {Path(f["file"]).stem: row(f, "hpstm") for f in r["report"]["per_file"]}
            else:
                baseline[n] = {"hpstm": row(r["report"], "hpstm"), "savgol": row(r["report"], "savgol")}
        extra["previous_model"] = {"note": "the model this one replaced, same commands with ESFP_HPSTM_MODEL "
                                           "pointing at it (no covariance calibration)", "results": baseline}
    if args.calibration:
        extra["covariance_calibration"] = json.loads(args.calibration.read_text())
    args.out.write_text(json.dumps(extra, indent=1) + "\n")
    for c in checks:
        print(f"{'MET    ' if c['met'] else 'NOT MET'} {c['target']}: {c['value']} (target {c['limit']})")


if __name__ == "__main__":
    main()
