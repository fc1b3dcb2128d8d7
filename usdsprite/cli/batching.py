"""``usdsprite batch``: the shots of a manifest on a Dask cluster."""

from __future__ import annotations

from usdsprite import errors
from usdsprite.cli import common


def cmd_batch(args) -> int:
    from usdsprite.batch import run_batch, table
    tls = {k: getattr(args, k) for k in ("tls_ca_file", "tls_cert", "tls_key") if getattr(args, k)}
    if tls and not args.scheduler:
        raise errors.UsageError("--tls-ca-file, --tls-cert and --tls-key are for --scheduler "
                                "(the local cluster makes its own TLS credentials)")
    if args.dashboard and args.scheduler:
        raise errors.UsageError("--dashboard is for the local cluster (a scheduler of your own "
                                "serves its dashboard where it was started)")
    with common.progress_bar(args, "batch") as progress:  # on a terminal; failures are said anyway
        results = run_batch(args.manifest, args.scheduler, say=lambda t: common.say(args, t), tls=tls,
                            worker_logs=args.traceback, dashboard=args.dashboard,
                            progress=progress, approved_only=args.approved_only)
    print(table(results))
    return errors.EXIT_OK if all(r.status in ("done", "held") for r in results) else errors.EXIT_BATCH


def add_parser(sub) -> None:
    """``batch``."""
    p = sub.add_parser("batch", help="run the shots of a TOML manifest on a Dask cluster")
    p.add_argument("manifest")
    p.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler, e.g. "
                   "tls://farm:8786 (default: a local cluster of 2 worker processes, TLS with "
                   "credentials made for the run)")
    p.add_argument("--tls-ca-file", metavar="PEM", help="with a tls:// --scheduler: the CA the "
                   "scheduler's certificate is signed by")
    p.add_argument("--tls-cert", metavar="PEM", help="with a tls:// --scheduler: this client's "
                   "certificate")
    p.add_argument("--tls-key", metavar="PEM", help="with a tls:// --scheduler: this client's key")
    p.add_argument("--approved-only", action="store_true", help="render and report only shots "
                   "whose remap is approved (usdsprite steer, Approve) and still as approved; the "
                   "others are matched and held (status 'held', not a failure)")
    p.add_argument("--dashboard", action="store_true", help="serve Dask's pages (the dashboard, "
                   "if bokeh is installed) for the local cluster on a free 127.0.0.1 port")
    p.set_defaults(func=cmd_batch)
