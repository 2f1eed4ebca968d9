#!/usr/bin/env python3
"""Label a dataset on a Ray cluster: one Ray task per shard (`labeler run --shard I/N`),
failed shards retried, then one `labeler merge` into OUT/NAME.

Needs only `ray` and the `labeler` binary on every node, and storage that every node sees at
the same path (the recordings, maps and OUT folders). Each task runs in `--workdir`.

    ray start --head                       # or a cluster: ray start --address HEAD:6379
    python3 python/labeler_ray.py --shards 8 --threads 4 --out /shared/out --name week42 \\
        -- --recordings /shared/recordings --maps /shared/maps --every 10m

Arguments after `--` go to every `labeler run`. The summary (one JSON object) goes to stdout;
the exit code is 0 when every shard and the merge succeeded, 3 when they finished but some
data was skipped (the manifest says what), 1 when a shard failed after its retries or the merge
failed.
"""

import argparse
import json
import os
import subprocess
import sys
import time


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--shards", type=int, required=True, help="number of shards N")
    p.add_argument("--threads", type=int, default=1, help="labeler threads (and Ray CPUs) per shard")
    p.add_argument("--out", default="out", help="output folder (shared storage)")
    p.add_argument("--name", default="dataset", help="dataset name: OUT/NAME")
    p.add_argument("--address", default=None, help="Ray cluster address (default: auto / local)")
    p.add_argument("--retries", type=int, default=2, help="retries of a failed shard")
    p.add_argument("--labeler", default="labeler", help="path of the labeler binary on the nodes")
    p.add_argument("--workdir", default=os.getcwd(), help="folder the commands run in")
    p.add_argument("run_args", nargs=argparse.REMAINDER, help="-- then arguments of labeler run")
    a = p.parse_args(argv)
    if a.run_args and a.run_args[0] == "--":
        a.run_args = a.run_args[1:]
    if a.shards < 1:
        p.error("--shards must be at least 1")
    return a


class ShardFailed(Exception):
    """A shard's labeler run exited with 1 or 2 (retried by Ray)."""


def label_shard(labeler, workdir, out, name, threads, run_args, index, count):
    """One shard: `labeler --json run ... --shard I/N`; exit 3 (data skipped) is success."""
    cmd = [labeler, "--json", "run", "--out", out, "--name", name, "--threads", str(threads)]
    cmd += run_args + ["--shard", f"{index}/{count}"]
    t0 = time.time()
    p = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True)
    if p.returncode not in (0, 3):
        raise ShardFailed(
            f"shard {index}/{count}: {' '.join(cmd)} exited {p.returncode}: {p.stderr.strip()}"
        )
    summary = json.loads(p.stdout.strip().splitlines()[-1])
    return {
        "shard": f"{index}/{count}",
        "exit": p.returncode,
        "seconds": time.time() - t0,
        "scans": summary.get("scans"),
        "up_to_date": summary.get("up_to_date"),
        "host": os.uname().nodename,
    }


def main(argv=None):
    a = parse_args(sys.argv[1:] if argv is None else argv)
    import ray  # imported here so that --help works without ray

    ray.init(address=a.address, log_to_driver=False)
    task = ray.remote(num_cpus=a.threads, max_retries=a.retries, retry_exceptions=[ShardFailed])(
        label_shard
    )
    t0 = time.time()
    refs = [
        task.remote(a.labeler, a.workdir, a.out, a.name, a.threads, a.run_args, i, a.shards)
        for i in range(1, a.shards + 1)
    ]
    shards, failed = [], []
    for i, ref in enumerate(refs, start=1):
        try:
            shards.append(ray.get(ref))
        except Exception as e:  # the shard failed after its retries
            failed.append(f"shard {i}/{a.shards}: {e}")
    result = {"shards": shards, "failed": failed, "label_seconds": time.time() - t0}
    code = 1 if failed else 0
    if not failed:
        width = len(str(a.shards))
        parts = [
            os.path.join(a.out, f"{a.name}-shard-{i:0{width}d}-of-{a.shards}")
            for i in range(1, a.shards + 1)
        ]
        cmd = [a.labeler, "--json", "merge", *parts, "--out", os.path.join(a.out, a.name)]
        p = subprocess.run(cmd, cwd=a.workdir, capture_output=True, text=True)
        if p.returncode in (0, 3):
            result["merge"] = json.loads(p.stdout.strip().splitlines()[-1])
            code = 3 if p.returncode == 3 or any(s["exit"] == 3 for s in shards) else 0
        else:
            result["merge_error"] = p.stderr.strip()
            code = 1
    result["seconds"] = time.time() - t0
    print(json.dumps(result))
    for f in failed:
        print(f, file=sys.stderr)
    if "merge_error" in result:
        print(result["merge_error"], file=sys.stderr)
    ray.shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
