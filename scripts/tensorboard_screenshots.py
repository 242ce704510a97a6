#!/usr/bin/env python
"""Screenshots of TensorBoard's views of a run or a sweep, in a headless Chromium.

    python scripts/tensorboard_screenshots.py LOGDIR OUT_DIR [--prefix NAME] [--chromium /usr/bin/chromium]

Starts ``tensorboard --logdir LOGDIR`` on a free local port, opens it in headless Chromium
through Playwright (``pip install playwright``; the browser is the system's, never downloaded)
and writes one PNG a view into OUT_DIR: ``<prefix>landing.png`` (what ``http://host:port/``
opens on), ``timeseries.png``, ``scalars.png``, ``text.png``, ``hparams.png`` (the table view),
``projector.png`` and ``images.png``, at 1400×1000 unless ``--width``/``--height``. It prints
each file and the run names TensorBoard lists. The browser is started as in docs/reports.md
("Checking it in a browser"): no sandbox, no GPU, no network beside the local server.
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

#: The views: file name -> (URL fragment, seconds to let the dashboard draw).
VIEWS = {
    "landing": ("", 8),
    "timeseries": ("#timeseries", 8),
    "scalars": ("#scalars", 6),
    "text": ("#text", 6),
    "hparams": ("#hparams", 8),
    "images": ("#images", 6),
    "projector": ("#projector", 15),
}
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(url: str, timeout: float = 90.0) -> None:
    end = time.time() + timeout
    while time.time() < end:
        try:
            urllib.request.urlopen(url, timeout=2).read()
            return
        except OSError:
            time.sleep(0.5)
    raise SystemExit(f"TensorBoard did not answer at {url} within {timeout:.0f} s")


def _runs(base: str) -> list[str]:
    """The run names TensorBoard lists (its /data/runs), once it has read the events."""
    names: list[str] = []
    for _ in range(30):
        names = json.loads(urllib.request.urlopen(f"{base}/data/runs", timeout=5).read())
        if names:
            break
        time.sleep(1)
    return names


def shoot(logdir: Path, out: Path, *, chromium: str, prefix: str = "", width: int = 1400, height: int = 1000,
          views: dict = VIEWS) -> list[Path]:
    """Start TensorBoard on ``logdir`` and write one screenshot a view into ``out``; returns the files."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        raise SystemExit("needs playwright: pip install playwright (the system's Chromium is used)") from None
    port = _free_port()
    base = f"http://127.0.0.1:{port}"
    tb = subprocess.Popen([sys.executable, "-m", "tensorboard.main", "--logdir", str(logdir), "--host", "127.0.0.1",
                           "--port", str(port), "--load_fast=false", "--reload_interval=0"],
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    files = []
    try:
        _wait_for(base)
        print("runs:", ", ".join(_runs(base)))
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
            # a fresh profile folder (Playwright's --user-data-dir)
            browser = pw.chromium.launch_persistent_context(profile, executable_path=chromium, args=CHROMIUM_ARGS,
                                                            viewport={"width": width, "height": height})
            try:
                for name, (fragment, wait) in views.items():
                    page = browser.new_page()
                    page.goto(f"{base}/{fragment}", wait_until="networkidle")
                    page.wait_for_timeout(wait * 1000)
                    path = out / f"{prefix}{name}.png"
                    page.screenshot(path=str(path))
                    page.close()
                    files.append(path)
                    print(path)
            finally:
                browser.close()
    finally:
        tb.terminate()
        tb.wait(timeout=30)
    return files


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("logdir", type=Path, help="what to give tensorboard --logdir: RUN/tb, or a sweep's folder")
    ap.add_argument("out", type=Path, help="the folder for the PNGs")
    ap.add_argument("--prefix", default="", help="prepended to each file name (e.g. sweep_)")
    ap.add_argument("--chromium", default="/usr/bin/chromium", help="the Chromium binary (default /usr/bin/chromium)")
    ap.add_argument("--width", type=int, default=1400)
    ap.add_argument("--height", type=int, default=1000)
    ap.add_argument("--views", default=",".join(VIEWS), help=f"comma-separated, of {', '.join(VIEWS)}")
    a = ap.parse_args(argv)
    if not a.logdir.is_dir():
        raise SystemExit(f"{a.logdir}: no such folder")
    unknown = set(a.views.split(",")) - set(VIEWS)
    if unknown:
        raise SystemExit(f"--views: unknown {', '.join(sorted(unknown))}; choose from {', '.join(VIEWS)}")
    shoot(a.logdir, a.out, chromium=a.chromium, prefix=a.prefix, width=a.width, height=a.height,
          views={k: VIEWS[k] for k in a.views.split(",")})
    return 0


if __name__ == "__main__":
    sys.exit(main())
