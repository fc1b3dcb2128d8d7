"""``usdsprite batch SHOTS.toml``: many shots on a Dask cluster (local, or any existing one).

Per shot: source (track) and target (import) in parallel, then match, then one render task
per frame chunk, then the report. A shot that fails does not stop the others; the end
prints a table of shots with status, time and outputs. Every task is idempotent
(:mod:`usdsprite.batch.tasks`), so a rerun redoes only what is missing or stale, and a
task lost with a worker is simply run again elsewhere.
"""

from __future__ import annotations

import hashlib
import json
import time
import uuid
from pathlib import Path
from dataclasses import dataclass, field

from usdsprite.batch import tasks
from usdsprite.batch.manifest import load_manifest
from usdsprite.errors import UsdSpriteError

__all__ = ["run_batch", "load_manifest", "ShotResult"]


@dataclass
class ShotResult:
    name: str
    status: str = "pending"
    error: str = ""
    started: float = field(default_factory=time.perf_counter)
    seconds: float = 0.0
    outputs: list[str] = field(default_factory=list)


def _security(tls: dict | None):
    """Dask security for a farm's scheduler: TLS files as the scheduler's admin gave them."""
    from distributed.security import Security
    if not tls:
        return None
    for key, path in tls.items():
        if path and not Path(path).is_file():
            from usdsprite.errors import InputError
            raise InputError(f"--{key.replace('_', '-')}: no such file", path=path)
    return Security(tls_ca_file=tls.get("tls_ca_file"), tls_client_cert=tls.get("tls_cert"),
                    tls_client_key=tls.get("tls_key"), require_encryption=True)


def tune_worker(dask_worker=None) -> None:
    """A batch worker's start: its process tuned as the command line's is
    (:func:`usdsprite.process.tune_for_command`; freed memory is given back, as a worker
    runs many tasks). Run on every worker of the cluster, those that join later included."""
    from usdsprite.process import tune_for_command
    tune_for_command(keep_memory=False)


def _worker_plugin():
    from distributed import WorkerPlugin

    class TunedProcess(WorkerPlugin):
        name = "usdsprite-process"

        def setup(self, worker):
            tune_worker(worker)
    return TunedProcess()


def _client(scheduler: str | None, tls: dict | None = None, worker_logs: bool = False,
            dashboard: bool = False):
    """A client of ``scheduler`` or of a local cluster of its own.

    The local cluster speaks TLS with credentials made for this run only
    (``security=True``), so another local process cannot hand it work (a plain
    ``Client("tcp://127.0.0.1:PORT").submit(...)`` would otherwise run code as this
    user); it serves no dashboard and listens on 127.0.0.1 ports the system picks.
    """
    import logging

    from distributed import Client, LocalCluster
    if scheduler:
        return Client(scheduler, timeout="20s", security=_security(tls)), None
    # the cluster's own chatter (ports, TLS notes, a worker's "Compute Failed ... Traceback"
    # for a shot that fails, which the table reports in one line) only with --traceback
    level = logging.WARNING if worker_logs else logging.CRITICAL
    logging.getLogger("distributed").setLevel(level)
    # Dask always runs an HTTP server beside the scheduler (dashboard_address=None means its
    # default port 8787, where a second batch then warns): here on a free local port, with
    # only the health route unless the dashboard is asked for
    import dask
    routes = {} if dashboard else {"distributed.scheduler.http.routes": ["distributed.http.health"]}
    with dask.config.set(routes):
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address="127.0.0.1:0",
                               scheduler_kwargs={"dashboard": dashboard}, scheduler_port=0,
                               security=True, silence_logs=level)
    return Client(cluster), cluster


def run_batch(manifest, scheduler: str | None = None, say=print,
              tls: dict | None = None, worker_logs: bool = False,
              dashboard: bool = False, progress=None, approved_only: bool = False) -> list[ShotResult]:
    """Run every shot of ``manifest``; return their results (status ``done`` or ``failed``).
    ``say``: a line for what needs telling (a step that failed, one not run, a shot already
    complete); ``progress(done, total, text)``: after every task that finished (the total grows
    as render chunks are known); ``tls``: ``tls_ca_file``, ``tls_cert``, ``tls_key`` paths for a
    TLS scheduler; ``worker_logs``: let the local cluster's workers print their own logs;
    ``approved_only``: render and report only shots whose remap holds an approval
    (``usdsprite steer``'s Approve); the others are matched and ``held``."""
    from distributed import as_completed

    shots = load_manifest(manifest)
    results = {s.name: ShotResult(s.name) for s in shots}
    # a shot whose every output is there and fresh is done without a cluster: a rerun of a
    # finished batch costs the checks, not a cluster's start (3 s on 2 cores)
    for shot in shots:
        res = results[shot.name]
        res.started = time.perf_counter()
        outputs = tasks.finished(shot)
        if outputs is not None and not _misplaced(shot, outputs):
            res.status, res.outputs = "done", outputs
            res.seconds = time.perf_counter() - res.started
            say(f"{shot.name}: already complete")
    shots = [s for s in shots if results[s.name].status != "done"]
    if not shots:
        return list(results.values())
    client, cluster = _client(scheduler, tls, worker_logs, dashboard)
    client.register_plugin(_worker_plugin())
    if dashboard and cluster is not None:
        say(f"Dask's pages: {cluster.dashboard_link}")
    outstanding = {s.name: 0 for s in shots}
    try:
        futures = {}
        pending = as_completed()

        def track(fut, shot, step):
            futures[fut] = (shot, step)
            outstanding[shot.name] += 1
            pending.add(fut)

        # task keys unique to this run and these inputs: two batches on one shared scheduler
        # with a shot of the same name must never be handed each other's results
        run = uuid.uuid4().hex[:8]
        ident = {s.name: f"{s.name}-{_digest(s)}-{run}" for s in shots}
        for shot in shots:
            several = len(shot.source) > 1
            srcs = []
            for k in range(len(shot.source)):
                name = f"{ident[shot.name]}-source" + (f"-{k + 1}" if several else "")
                step = f"source take {k + 1}" if several else "source"
                try:
                    parts = tasks.track_spans(shot, k)
                except UsdSpriteError:
                    parts = None  # the source task meets the problem, and the shot says it
                if parts:  # a long take: tracked in chunks over the workers, then stitched
                    chunk_futures = [client.submit(tasks.track_chunk_task, shot, k, a, b, pure=False,
                                                   key=f"{name}-track-{a}-{b}") for a, b in parts]
                    for (a, b), fut in zip(parts, chunk_futures):
                        track(fut, shot, f"{step} tracking {a}-{b}")
                    srcs.append(client.submit(tasks.stitch_task, shot, k, *chunk_futures, pure=False,
                                              key=name))
                else:
                    srcs.append(client.submit(tasks.source_task, shot, k, pure=False, key=name))
            tgt = client.submit(tasks.target_task, shot, key=f"{ident[shot.name]}-target", pure=False)
            for k, src in enumerate(srcs):
                track(src, shot, f"source take {k + 1}" if several else "source")
            track(tgt, shot, "target")
            track(client.submit(tasks.match_task, shot, tgt, *srcs, key=f"{ident[shot.name]}-match",
                                pure=False), shot, "match")
        done = 0
        for fut in pending:
            shot, step = futures[fut]
            res = results[shot.name]
            outstanding[shot.name] -= 1
            done += 1
            if fut.status == "error":
                if res.status == "failed":  # a step after the one that failed: it never ran
                    say(f"[{done}/{len(futures)}] {shot.name}: {step} not run ({res.error.split(':')[0]} "
                        "failed)")
                else:
                    res.status, res.error = "failed", f"{step}: {_one_line(fut.exception())}"
                    say(f"[{done}/{len(futures)}] {shot.name}: {step} failed: "
                        f"{_one_line(fut.exception())}")
            else:
                value = fut.result()
                if progress is not None:
                    progress(done, len(futures), f"{shot.name}: {step} done")
                if step == "match":
                    res.outputs.append(value)
                    why = _unapproved(value) if approved_only else ""
                    if why:
                        res.status, res.error = "held", f"not rendered: {why}"
                        say(f"{shot.name}: held, not rendered: {why}")
                        res.seconds = time.perf_counter() - res.started
                        continue
                    parts = [client.submit(tasks.render_task, shot, value, a, b,
                                           key=f"{ident[shot.name]}-render-{a}-{b}", pure=False)
                             for a, b in tasks.chunks(shot, value)]
                    for part in parts:
                        track(part, shot, "render chunk")
                    res.outputs.append(str(shot.output / "exr" / "sprite.####.exr"))
                    if shot.report:
                        track(client.submit(tasks.report_task, shot, value, *parts,
                                            key=f"{ident[shot.name]}-report", pure=False), shot, "report")
                elif step == "report":
                    res.outputs.append(value)
            if outstanding[shot.name] == 0 and res.status not in ("failed", "held"):
                misplaced = _misplaced(shot, res.outputs)
                if misplaced:
                    res.status, res.error = "failed", f"outputs not where the manifest says: {misplaced}"
                else:
                    res.status = "done"
            res.seconds = time.perf_counter() - res.started
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return list(results.values())


def _unapproved(remap: str) -> str:
    """Why ``remap`` is not approved, or nothing if it is."""
    from usdsprite.steer.steering import approval_of
    approval = approval_of(remap)
    if approval is None:
        return f"{remap} is not approved (usdsprite steer {remap}, then Approve)"
    if not approval["holds"]:
        return (f"{remap} was matched again since {approval['by']} approved it on "
                f"{approval['at']}: approve it again")
    return ""


def _digest(shot) -> str:
    """A short hash of everything a shot is made of."""
    doc = json.dumps({"name": shot.name, "source": shot.source, "target": shot.target,
                      "output": str(shot.output), "match": shot.match, "render": shot.render},
                     sort_keys=True, default=str)
    return hashlib.sha256(doc.encode()).hexdigest()[:12]


def _misplaced(shot, outputs) -> str:
    """The first output that is not inside the shot's own folder, or that is missing."""
    home = Path(shot.output).resolve()
    for out in outputs:
        path = Path(out)
        if not path.resolve().is_relative_to(home):
            return str(path)
        if "#" not in path.name and not path.exists():
            return str(path)
    return ""


def _one_line(exc) -> str:
    text = " ".join(str(exc).split())
    return text[:300] or type(exc).__name__


def table(results: list[ShotResult]) -> str:
    rows = [f"{'shot':16} {'status':8} {'seconds':>8}  outputs"]
    for r in results:
        rows.append(f"{r.name:16} {r.status:8} {r.seconds:8.1f}  "
                    + (", ".join(r.outputs) if r.status == "done" else r.error))
    return "\n".join(rows)
