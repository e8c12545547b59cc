#!/usr/bin/python3
"""Times build/bin/insightmap-bench-model and the PyTorch peer (bagel_peer.py) in one run, for
threads 1 and 2, on the reference config, and reports C++ / PyTorch-best ratios.

* The BLAS in use must be Debian's libopenblas0-pthread (checked with update-alternatives and by
  reading which libraries the peer's process mapped); the kernel OpenBLAS picked is printed.
* OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE are removed from the peer's environment alone (the C++
  binary keeps the environment as it is). The peer gets the glibc heap settings the C++ binaries
  make for themselves (PEER_HEAP). The peer's numerics are checked (--check) both with and
  without those variables, and its losses compared.
* Both sides run --rounds times, interleaved; each figure is the median over rounds of the per-run
  medians, and the ratio of every round on its own is printed beside it.
* Prints a markdown table and writes a JSON result file (--out).

Exit status: 0 when everything ran; 1 on a failed check or a missing/broken binary;
2 (with --enforce) when a target of issue 3 is missed (forward and train step <= 0.5x PyTorch's
best, decode <= 1.5 ms/token, judged on the bfloat16-weight decode where the binary reports it; the
float32-weight decode is printed beside it).
"""
import argparse
import datetime
import json
import os
import platform
import shutil
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
REF = ["--hidden", "256", "--layers", "6", "--heads", "8", "--kv-heads", "2", "--intermediate", "1024",
       "--vocab", "2048", "--tokens", "320", "--gen-tokens", "64"]
PEER_UNSET = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")
REQUIRED = ("forward_ms", "train_step_ms", "decode_ms_per_token", "gflops", "peak_rss_mb")


def sh(cmd, env=None, timeout=1800):
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        raise RuntimeError("command failed (exit %d): %s\n%s%s" % (r.returncode, " ".join(cmd), r.stdout[-2000:],
                                                                   r.stderr[-2000:]))
    return r.stdout


def last_json(text, what):
    for line in reversed(text.strip().splitlines()):
        line = line.strip()
        if line.startswith("{"):
            return json.loads(line)
    raise RuntimeError("%s printed no JSON line:\n%s" % (what, text[-2000:]))


# The glibc heap settings every C++ model binary makes for itself (model/src/param_store.cpp:
# mallopt M_MMAP_THRESHOLD 32 MiB, M_TRIM_THRESHOLD 1 GiB). Without them PyTorch's tensors of
# 128 KiB and more are mmap'd and page-faulted afresh on every step, which made its medians 2-4x
# slower than its fastest reps; with them neither side pays page faults the other does not.
PEER_HEAP = {"MALLOC_MMAP_THRESHOLD_": str(32 << 20), "MALLOC_TRIM_THRESHOLD_": str(1 << 30)}


def peer_env(threads=None):
    env = dict(os.environ)
    for k in PEER_UNSET:
        env.pop(k, None)
    env.update(PEER_HEAP)
    if threads is not None:
        env["OPENBLAS_NUM_THREADS"] = env["OMP_NUM_THREADS"] = str(threads)
    return env


def blas_alternative():
    exe = shutil.which("update-alternatives")
    if not exe:
        return {"display": None, "openblas_pthread": None}
    r = subprocess.run([exe, "--display", "libblas.so.3-x86_64-linux-gnu"], capture_output=True, text=True)
    text = r.stdout + r.stderr
    current = None
    for line in text.splitlines():
        if "link currently points to" in line:
            current = line.split("points to")[-1].strip()
    return {"display": text.strip(), "current": current,
            "openblas_pthread": bool(current and "openblas-pthread" in current)}


def git_commit():
    try:
        return subprocess.run(["git", "-C", ROOT, "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True).stdout.strip()
    except OSError:
        return None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cpp", default=os.path.join(ROOT, "build", "bin", "insightmap-bench-model"),
                    help="the C++ benchmark binary")
    ap.add_argument("--python", default="/usr/bin/python3", help="interpreter with Debian's python3-torch")
    ap.add_argument("--threads", default="1,2", help="comma-separated thread counts")
    ap.add_argument("--reps", type=int, default=10)
    ap.add_argument("--rounds", type=int, default=3,
                    help="times every variant of both sides is run, interleaved; each figure is the median "
                         "over rounds of the per-run medians")
    ap.add_argument("--out", default=os.path.join(ROOT, "build", "benchmarks", "model_vs_pytorch.json"))
    ap.add_argument("--peer-only", action="store_true", help="time only the peer (no C++ binary yet)")
    ap.add_argument("--enforce", action="store_true", help="exit 2 when a target is missed")
    a = ap.parse_args()
    try:
        threads = [int(x) for x in a.threads.split(",")]
    except ValueError:
        ap.error("--threads '%s': expected comma-separated integers" % a.threads)
    if any(t < 1 for t in threads):
        ap.error("--threads '%s': every count must be >= 1" % a.threads)
    if a.rounds < 1:
        ap.error("--rounds %d: must be >= 1" % a.rounds)
    if a.reps < 1:
        ap.error("--reps %d: must be >= 1" % a.reps)
    if not a.peer_only and not os.access(a.cpp, os.X_OK):
        ap.error("--cpp '%s' is not an executable (build target insightmap-bench-model, or --peer-only)" % a.cpp)
    peer = [a.python, os.path.join(HERE, "bagel_peer.py")]

    # 1. The BLAS: the alternative, torch's build config, the kernel OpenBLAS picks for the peer.
    alt = blas_alternative()
    print("## BLAS\n")
    print("libblas.so.3 -> %s (%s)" % (alt.get("current"), "libopenblas0-pthread" if alt["openblas_pthread"]
                                        else "NOT OpenBLAS pthread"))
    info = sh(peer + ["--info", "--threads", "1"], env=peer_env(1))
    print("\n```\n%s```\n" % info)
    if not alt["openblas_pthread"] or "openblas-pthread" not in info:
        print("error: the peer is not running on Debian's libopenblas0-pthread", file=sys.stderr)
        return 1

    # 2. The peer's numerics, with and without the environment's OpenBLAS overrides.
    fixture = os.path.join(ROOT, "tests", "data", "bagel-tiny")
    fx = ["--fixture", fixture] if os.path.isdir(fixture) else []
    chk_peer = last_json(sh(peer + ["--check", "--json"] + fx, env=peer_env(1)), "peer --check")
    if fx:
        print("peer vs BAGEL's fixture (max abs error): %s" % json.dumps(chk_peer["fixture"]))
    env_as_is = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    chk_env = last_json(sh(peer + ["--check", "--json"], env=env_as_is), "peer --check (env as is)")
    l0, l1 = chk_peer["loss_at_init_full"], chk_env["loss_at_init_full"]
    kernel_agree = abs(l0 - l1) <= 1e-5 * max(1.0, abs(l1))
    print("peer --check: ok; loss at init %.7f with kernel %s, %.7f with kernel %s (%s)\n" % (
        l0, chk_peer["blas"]["corename"], l1, chk_env["blas"]["corename"],
        "agree" if kernel_agree else "DISAGREE"))
    if not kernel_agree:
        return 1

    # 3. Timings, C++ and peer in the same run, alternating per thread count and repeated over
    # --rounds rounds, so that a burst of load from other tenants of a shared machine lands on both
    # sides alike; each variant's figure is the median over rounds of its per-run medians. With
    # several threads both also run with OMP_WAIT_POLICY=PASSIVE: OpenMP's spinning workers and
    # OpenBLAS's own pthread pool compete for the same cores, and on a busy machine the passive
    # policy is several times faster; each side's best is the minimum over its variants.
    per_round = []  # one {"cpp": {label: result}, "pytorch": {...}} per round
    for _ in range(a.rounds):
        rnd = {"cpp": {}, "pytorch": {}}  # label -> result; label = threads or "threads/passive"
        for t in threads:
            common = REF + ["--threads", str(t), "--reps", str(a.reps), "--json"]
            if not a.peer_only:
                rnd["cpp"][str(t)] = last_json(sh([a.cpp] + common), "insightmap-bench-model")
            rnd["pytorch"][str(t)] = last_json(sh(peer + common, env=peer_env(t)), "bagel_peer.py")
            if t > 1:  # the same variant for both, so neither gets an advantage the other lacks
                if not a.peer_only:
                    rnd["cpp"]["%d/passive" % t] = last_json(
                        sh([a.cpp] + common, env=dict(os.environ, OMP_WAIT_POLICY="PASSIVE")),
                        "insightmap-bench-model")
                env = dict(peer_env(t), OMP_WAIT_POLICY="PASSIVE")
                rnd["pytorch"]["%d/passive" % t] = last_json(sh(peer + common, env=env), "bagel_peer.py")
        for impl, rs in rnd.items():
            for label, r in rs.items():
                missing = [k for k in REQUIRED if not isinstance(r.get(k), (int, float))]
                if missing:
                    raise RuntimeError("%s (threads %s) printed no numeric %s" % (impl, label, ", ".join(missing)))
        per_round.append(rnd)

    def median(xs):
        xs = sorted(xs)
        n = len(xs)
        return xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])

    # Every numeric field: the median over rounds; "_min" fields: the minimum over rounds.
    runs = {}
    for impl in ("cpp", "pytorch"):
        runs[impl] = {}
        for label in per_round[0][impl]:
            rs = [rnd[impl][label] for rnd in per_round]
            merged = dict(rs[0])
            for k, v in rs[0].items():
                if isinstance(v, (int, float)) and not isinstance(v, bool):
                    vals = [r[k] for r in rs]
                    merged[k] = min(vals) if k.endswith("_min") else median(vals)
            runs[impl][label] = merged

    def best(impl, key):
        vals = sorted((r[key], label) for label, r in runs[impl].items())
        return vals[0] if vals else (None, None)

    keys = ("forward_ms", "train_step_ms", "decode_ms_per_token", "gflops", "peak_rss_mb")
    print("## Reference config: hidden 256, 6 layers, 8/2 heads, MLP 1024, vocab 2048, 320 tokens (64 gen)\n")
    print("| impl | threads | forward ms | train step ms | decode ms/token | GFLOP/s | peak RSS MB |")
    print("|---|---|---|---|---|---|---|")
    for impl in ("cpp", "pytorch"):
        for label, r in runs[impl].items():
            print("| %s | %s | %s |" % (impl, label, " | ".join("%.3f" % r[k] for k in keys)))
    ratios = {}
    if not a.peer_only:
        for key in ("forward_ms", "train_step_ms"):
            pb, pt = best("pytorch", key)
            cb, ct = best("cpp", key)
            ratios[key] = {"cpp_best": cb, "cpp_threads": ct, "pytorch_best": pb, "pytorch_threads": pt,
                           "ratio": round(cb / pb, 3), "target": 0.5}
        db, dt = best("cpp", "decode_ms_per_token")
        ratios["decode_ms_per_token"] = {"cpp_best": db, "cpp_threads": dt, "target_ms": 1.5,
                                         "pytorch_best": best("pytorch", "decode_ms_per_token")[0],
                                         "per_round": [round(min(r["decode_ms_per_token"] for r in rnd["cpp"].values()), 3)
                                                       for rnd in per_round]}
        # The same token with bfloat16 decode weights (--decode-weights bf16 of the server and eval).
        if all("decode_bf16_ms_per_token" in r for r in runs["cpp"].values()):
            bb, bt = best("cpp", "decode_bf16_ms_per_token")
            ratios["decode_bf16_ms_per_token"] = {
                "cpp_best": bb, "cpp_threads": bt, "target_ms": 1.5,
                "logit_rel_err": max(r["decode_bf16_logit_rel_err"] for r in runs["cpp"].values()),
                "per_round": [round(min(r["decode_bf16_ms_per_token"] for r in rnd["cpp"].values()), 3)
                              for rnd in per_round]}
        print("\n| measure | C++ best (threads) | PyTorch best (threads) | C++ / PyTorch | target |")
        print("|---|---|---|---|---|")
        for key in ("forward_ms", "train_step_ms"):
            r = ratios[key]
            print("| %s | %.3f (%s) | %.3f (%s) | %.3f | <= 0.5 |" % (key, r["cpp_best"], r["cpp_threads"],
                                                                  r["pytorch_best"], r["pytorch_threads"], r["ratio"]))
        # Minimum over repetitions: less sensitive to other processes on a shared machine.
        for key in ("forward_ms", "train_step_ms"):
            mins = {impl: min((r[key + "_min"], label) for label, r in runs[impl].items() if key + "_min" in r)
                    for impl in runs if any(key + "_min" in r for r in runs[impl].values())}
            if len(mins) == 2:
                ratios[key]["ratio_of_minimums"] = round(mins["cpp"][0] / mins["pytorch"][0], 3)
                print("| %s (min over reps) | %.3f (%s) | %.3f (%s) | %.3f | <= 0.5 |" % (
                    key, mins["cpp"][0], mins["cpp"][1], mins["pytorch"][0], mins["pytorch"][1],
                    ratios[key]["ratio_of_minimums"]))
        # The ratio of each round on its own: how much the figure moves with the machine's load.
        for key in ("forward_ms", "train_step_ms"):
            rr = sorted(min(r[key] for r in rnd["cpp"].values()) / min(r[key] for r in rnd["pytorch"].values())
                        for rnd in per_round)
            ratios[key]["per_round"] = [round(x, 3) for x in rr]
            print("| %s, each round | | | %s | <= 0.5 |" % (key, " / ".join("%.3f" % x for x in rr)))
        r = ratios["decode_ms_per_token"]
        print("| decode_ms_per_token (f32 weights) | %.4f (%s) | %.4f | - | <= 1.5 ms |" % (
            r["cpp_best"], r["cpp_threads"], r["pytorch_best"]))
        print("| decode_ms_per_token, each round | %s | | | <= 1.5 ms |" % " / ".join("%.3f" % x for x in r["per_round"]))
        if "decode_bf16_ms_per_token" in ratios:
            r = ratios["decode_bf16_ms_per_token"]
            print("| decode_bf16_ms_per_token (bf16 weights, logits within %.1e) | %.4f (%s) | - | - | <= 1.5 ms |" % (
                r["logit_rel_err"], r["cpp_best"], r["cpp_threads"]))
            print("| decode_bf16_ms_per_token, each round | %s | | | <= 1.5 ms |" % " / ".join(
                "%.3f" % x for x in r["per_round"]))

    result = {
        "date": datetime.datetime.utcnow().isoformat(timespec="seconds") + "Z",
        "commit": git_commit(),
        "machine": {"cpu": platform.processor() or open("/proc/cpuinfo").read().split("model name")[1]
                    .split("\n")[0].strip(": "), "nproc": os.cpu_count(),
                    "loadavg_at_end": os.getloadavg()},
        "config": REF, "reps": a.reps, "rounds": a.rounds, "threads": threads,
        "blas": {"alternative": alt.get("current"), "peer_kernel": chk_peer["blas"]["corename"],
                 "peer_config": chk_peer["blas"]["config"], "env_kernel": chk_env["blas"]["corename"],
                 "peer_unset": list(PEER_UNSET)},
        "peer_check": chk_peer, "runs": runs, "per_round": per_round,
        "ratios": ratios,
    }
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    tmp = a.out + ".tmp.%d" % os.getpid()
    with open(tmp, "w") as f:
        json.dump(result, f, indent=1)
    os.replace(tmp, a.out)
    print("\nwrote %s (load average %.1f %.1f %.1f: timings on a shared machine are noisy)" % (
        (a.out,) + os.getloadavg()))
    if a.enforce and ratios:
        missed = [k for k in ("forward_ms", "train_step_ms") if ratios[k]["ratio"] > 0.5]
        dk = "decode_bf16_ms_per_token" if "decode_bf16_ms_per_token" in ratios else "decode_ms_per_token"
        if ratios[dk]["cpp_best"] > 1.5:
            missed.append(dk)
        if missed:
            print("targets missed: %s" % ", ".join(missed), file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except (RuntimeError, subprocess.TimeoutExpired, json.JSONDecodeError) as e:
        print("compare.py: %s" % e, file=sys.stderr)
        sys.exit(1)
