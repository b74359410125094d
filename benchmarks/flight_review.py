"""PX4's Flight Review run offline on ULogs, as its repository runs it: `app/setup_db.py`, then `app/serve.py -f
LOG.ulg` (a local bokeh server for one log); the report page fetched once over loopback HTTP, as a browser would,
and its bokeh document pulled from the same session (bokeh.client). Prints, per log, the report's heading (Flight
Review titles it from MAV_TYPE), every plot it made (each bokeh figure of the document, in page order, by its
title; the position plot has none), whether it drew the map (the page's Leaflet map of `vehicle_gps_position`)
and every error the plotting code printed; writes them as JSON with `--json`.

Not a test of the default suite (Flight Review and bokeh are not this project's dependencies); an acceptance
check of our ULogs (docs/logs.md "Flight Review"). Run it with a throwaway venv, never the project's:

    # Flight Review's code: a snapshot of github.com/PX4/flight_review, its app/ folder (the plotting code
    # under app/plot_app), e.g. `git clone https://github.com/PX4/flight_review /tmp/flight_review`
    python3.11 -m venv /tmp/fr-venv
    /tmp/fr-venv/bin/pip install -r /tmp/flight_review/app/requirements.txt
    /tmp/fr-venv/bin/python benchmarks/flight_review.py --flight-review /tmp/flight_review RUN/logs/*.ulg \
        [--pid-analysis] [--json benchmarks/results/flight_review.json]

What it does to the checkout: writes `app/config_user.ini` (only one this script wrote before, recognised by its
first line) so that Flight Review keeps its database and cache in a temporary folder, prints its verbose
plotting errors (`[debug] verbose_output = 1`: each dataset or field a plot asked for and the log lacks) and
fetches nothing from the internet: its airframe, parameter and event metadata URLs point to a missing local file,
and the server runs with every proxy variable set to a closed loopback port (its GitHub releases query too).
The server listens on 127.0.0.1 only; `BROWSER=true` keeps `-f` from opening a browser.

Errors are split as the plotting code reports them: `missing_topics` (a plot's dataset not in the log: most
plots of a log are optional, Flight Review skips them), `missing_fields` (a topic that is logged but lacks a
field a plot reads: a real mismatch), and `errors` (anything else it printed: "Error in ... plot", tracebacks,
"Internal Error").
"""

from __future__ import annotations

import argparse
import html
import json
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

MARKER = "# written by etasmc_sitl benchmarks/flight_review.py"
CONFIG = """{marker}
[general]
storage_path = {storage}
airframes_url = file://{storage}/missing/airframes.xml
parameters_url = file://{storage}/missing/parameters.xml
events_url = file://{storage}/missing/all_events.json.xz
[debug]
print_timing = 0
verbose_output = 1
"""
HEADING = re.compile(r"<td><h3>(.*?)</h3></td>", re.S)
TOKEN = re.compile(r'"token":\s*"([^"]+)"')
POS_DATAS = re.compile(r"var pos_datas = (\[.*?\]);", re.S)
# DataPlot's verbose lines: "<class 'KeyError'> (topic): 'field'", "<class 'IndexError'> (topic): list index ..."
VERBOSE = re.compile(r"^<class '(\w+)'> \(([^)]*)\): (.*)$")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def write_config(app: Path, storage: Path) -> None:
    cfg = app / "config_user.ini"
    if cfg.exists() and not cfg.read_text().startswith(MARKER):
        sys.exit(f"{cfg} exists and was not written by this script: move it away first")
    cfg.write_text(CONFIG.format(marker=MARKER, storage=storage))


def fetch_page(url: str, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            # a direct connection to our own server, whatever proxy the environment names
            opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
            with opener.open(url, timeout=max(1.0, deadline - time.monotonic())) as r:
                return r.read().decode("utf-8", "replace")
        except (ConnectionError, urllib.error.URLError, TimeoutError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def figures(doc) -> list[str]:
    """Every bokeh figure of the document, depth first in layout order (the page's order), by title ("" none)."""
    from bokeh.models import LayoutDOM, Plot

    out: list[str] = []

    def walk(m) -> None:
        if isinstance(m, Plot):
            out.append(m.title.text if m.title is not None else "")
            return
        for child in getattr(m, "children", None) or []:
            walk(child[0] if isinstance(child, tuple) else child)

    for root in doc.roots:
        if isinstance(root, LayoutDOM):
            walk(root)
    return out


def review(app: Path, log: Path, page: str, timeout_s: float) -> dict:
    """One report page of one log: serve.py -f LOG, one GET and the session's document pulled, the server
    stopped; what the page, its document and the server's output say."""
    from bokeh.client import pull_session
    from bokeh.util.token import get_session_id

    port = free_port()
    env = dict(os.environ, BROWSER="true", PYTHONUNBUFFERED="1")
    for k in ("http_proxy", "https_proxy", "HTTP_PROXY", "HTTPS_PROXY", "all_proxy", "ALL_PROXY"):
        env[k] = "http://127.0.0.1:9"         # discard port, closed: every outside download fails at once
    env.pop("no_proxy", None)
    env.pop("NO_PROXY", None)
    with tempfile.TemporaryFile("w+") as out:
        proc = subprocess.Popen([sys.executable, "serve.py", "-f", str(log), "--port", str(port), "--address",
                                 "127.0.0.1"], cwd=app, stdout=out, stderr=subprocess.STDOUT, env=env, text=True)
        try:
            query = {"log": str(log)} if page == "main" else {"plots": "pid_analysis", "log": str(log)}
            text = fetch_page(f"http://127.0.0.1:{port}/plot_app?{urllib.parse.urlencode(query)}", timeout_s)
            token = TOKEN.search(text)
            plots: list[str] = []
            if token:
                session = pull_session(session_id=get_session_id(token.group(1)), url=f"http://127.0.0.1:{port}/plot_app")
                try:
                    plots = figures(session.document)
                finally:
                    session.close()
        finally:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        out.seek(0)
        printed = out.read().splitlines()
    heading = HEADING.search(text)
    pos = POS_DATAS.search(text)
    missing_topics, missing_fields, errors = set(), set(), []
    in_traceback = False
    for line in printed:
        m = VERBOSE.match(line.strip())
        if m:
            kind, topic, detail = m.groups()
            if kind == "IndexError" and "list index out of range" in detail:
                missing_topics.add(topic)
            else:
                missing_fields.add(f"{topic}: {kind} {detail}")
            continue
        if line.startswith("Traceback"):
            in_traceback = True
        if in_traceback or re.search(r"Error|error|Exception", line) and "Download error" not in line \
                and not line.startswith("Downloading"):
            errors.append(line)
        if in_traceback and line and not line.startswith((" ", "Traceback")):
            in_traceback = False
    if "Internal Server Error" in text:
        errors.append("the page says: Internal Server Error")
    return {"log": str(log), "page": page, "heading": re.sub(r"<[^>]+>", "", html.unescape(heading.group(1))) if heading else None,
            "plots": plots, "map": pos is not None, "map_points": len(json.loads(pos.group(1))) if pos else 0,
            "missing_topics": sorted(missing_topics), "missing_fields": sorted(missing_fields), "errors": errors}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("logs", nargs="+", type=Path)
    p.add_argument("--flight-review", type=Path, required=True, help="a checkout of PX4/flight_review")
    p.add_argument("--pid-analysis", action="store_true", help="the PID analysis page too")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds per page")
    p.add_argument("--json", type=Path, help="write the results here")
    p.add_argument("--source", help="what the checkout is, for the JSON (e.g. 'PX4/flight_review@26c8707')")
    args = p.parse_args(argv)
    app = args.flight_review.resolve() / "app"
    if not (app / "serve.py").is_file():
        sys.exit(f"{app}/serve.py: not a Flight Review checkout")
    results = []
    with tempfile.TemporaryDirectory(prefix="flight-review-") as storage:
        write_config(app, Path(storage))
        subprocess.run([sys.executable, "setup_db.py"], cwd=app, check=True, capture_output=True)
        for log in args.logs:
            for page in ("main", "pid_analysis") if args.pid_analysis else ("main",):
                r = review(app, log.resolve(), page, args.timeout)
                r["log"] = str(log)                       # as given (the recorded figures name no machine's paths)
                results.append(r)
                print(f"{log} [{page}]: {r['heading']!r}, {len(r['plots'])} plots, map "
                      f"{'yes (%d points)' % r['map_points'] if r['map'] else 'no'}, {len(r['errors'])} errors, "
                      f"{len(r['missing_fields'])} missing fields")
                for t in r["plots"]:
                    print(f"    plot: {t or '(untitled: the position plot)'}")
                for e in r["missing_fields"]:
                    print(f"    missing field: {e}")
                for e in r["errors"]:
                    print(f"    error: {e}")
                print(f"    topics asked for and not logged: {', '.join(r['missing_topics']) or '-'}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        record = {"benchmark": "flight_review", "when": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                  "method": "app/serve.py -f LOG, one GET of /plot_app (and ?plots=pid_analysis), the session's bokeh "
                            "document pulled; plots = its figures; errors as printed by the plotting code",
                  "flight_review": args.source or str(args.flight_review), "results": results}
        args.json.write_text(json.dumps(record, indent=2) + "\n")
    return 1 if any(r["errors"] or r["missing_fields"] for r in results) else 0


if __name__ == "__main__":
    raise SystemExit(main())
