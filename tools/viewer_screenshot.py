"""Renew docs/viewer.png: a scenario in the batch simulator served to rerun's web viewer,
loaded in headless Chromium, screenshot once the recording is on screen.

    pip install -e '.[docs]'          # websocket-client, to drive Chromium (DevTools)
    apt-get install chromium          # Debian's; or --chromium PATH
    python tools/viewer_screenshot.py [--scenario fig4_32_pitchfork] [--out docs/viewer.png]

The viewer is the one `swarm sim SCENARIO --rerun web=PORT` serves (its layout is
swarm/viewer.py's blueprint), at its final time; Chromium renders WebGL in software
(SwiftShader). Exit 0 with the file written, else one line saying what failed.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Chromium on a closed network: no background traffic, no sandbox (root in a container)
FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]


class Failed(Exception):
    pass


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def serve(scenario: str, port: int) -> tuple[subprocess.Popen, str]:
    """`swarm sim SCENARIO --rerun web=PORT` until it serves the finished recording: the
    process and the viewer's address."""
    env = {**os.environ, "RERUN_TELEMETRY_ENABLED": "false"}
    sim = subprocess.Popen([sys.executable, "-m", "swarm", "sim", scenario, "--quiet",
                            "--rerun", f"web={port}"], cwd=ROOT, env=env, text=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    for line in sim.stderr:
        if "keeps the recording at " in line:
            return sim, line.split("keeps the recording at ", 1)[1].split()[0]
    raise Failed(f"swarm sim {scenario} ended (exit {sim.wait()}) before serving the viewer")


def capture(chromium: str, url: str, out: Path, size: tuple[int, int], wait: float) -> None:
    """Chromium (DevTools protocol) loads ``url``, waits ``wait`` [s], and writes a PNG."""
    try:
        import websocket
    except ImportError:
        raise Failed("no websocket-client: pip install -e '.[docs]'") from None
    debug = _free_port()
    with tempfile.TemporaryDirectory() as profile:
        browser = subprocess.Popen([chromium, *FLAGS, f"--user-data-dir={profile}",
                                    f"--window-size={size[0]},{size[1]}",
                                    f"--remote-debugging-port={debug}", "about:blank"],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            page = _page(debug, browser)
            ws = websocket.create_connection(page, suppress_origin=True, timeout=60)
            ids = iter(range(1, 1 << 30))

            def call(method: str, **params):
                n = next(ids)
                ws.send(json.dumps({"id": n, "method": method, "params": params}))
                while True:
                    msg = json.loads(ws.recv())
                    if msg.get("id") == n:
                        if "error" in msg:
                            raise Failed(f"Chromium: {method}: {msg['error']}")
                        return msg.get("result", {})

            call("Emulation.setDeviceMetricsOverride", width=size[0], height=size[1],
                 deviceScaleFactor=1, mobile=False)
            call("Page.navigate", url=url)
            time.sleep(wait)  # the viewer's wasm loads, then the recording streams in
            png = base64.b64decode(call("Page.captureScreenshot", format="png")["data"])
            ws.close()
        finally:
            browser.terminate()
            browser.wait(10)
    out.write_bytes(png)


def _page(port: int, browser: subprocess.Popen) -> str:
    end = time.monotonic() + 30
    while time.monotonic() < end and browser.poll() is None:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=2) as r:
                tabs = json.load(r)
            return next(t["webSocketDebuggerUrl"] for t in tabs if t["type"] == "page")
        except (OSError, StopIteration, ValueError):
            time.sleep(0.2)
    raise Failed("Chromium did not open its DevTools port")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="fig4_32_pitchfork")
    p.add_argument("--out", default=str(ROOT / "docs" / "viewer.png"))
    p.add_argument("--chromium", default=shutil.which("chromium") or "/usr/bin/chromium")
    p.add_argument("--size", default="1600x1000", help="WIDTHxHEIGHT [px]")
    p.add_argument("--wait", type=float, default=25.0,
                   help="seconds for the viewer to load before the screenshot")
    args = p.parse_args()
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        print(f"viewer_screenshot: --size: {args.size[:200]!r}: give WIDTHxHEIGHT",
              file=sys.stderr)
        return 2
    if not Path(args.chromium).exists():
        print(f"viewer_screenshot: no Chromium at {args.chromium} (apt-get install "
              "chromium, or --chromium PATH)", file=sys.stderr)
        return 2
    sim = None
    try:
        sim, url = serve(args.scenario, _free_port())
        capture(args.chromium, url, Path(args.out), (w, h), args.wait)
    except Failed as exc:
        print(f"viewer_screenshot: {exc}", file=sys.stderr)
        return 1
    finally:
        if sim is not None and sim.poll() is None:
            sim.send_signal(signal.SIGINT)  # the viewer stops with it
            sim.wait(30)
    print(f"viewer_screenshot: wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
