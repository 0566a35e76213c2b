"""Time to first paint of `stsopt view` in headless Chromium, and the cost of a rollout video.

    .venv/bin/python benchmarks/view_timing.py ARTIFACT... [--shots DIR [--value V]] [--video-of ARTIFACT]

Page: starts `stsopt view ARTIFACT...` on a free port, opens it in headless Chromium (software WebGL,
tests/cdp.py) and polls screenshots until the robot is on the canvas (dark pixels, as the browser
test counts them). Reports the time from the command's start to its "ready" line, and from opening
the page (and from the command's start) to the first screenshot with the robot. With --shots, saves
the page at the initial force and after moving the first slider (force, or time for recordings) to
its end, or to --value (docs/img/viewer_*.png).

Video: with --video-of, simulates that manifold at M = 150 N, h = 4 s (a 10 s rollout: 8 s of pull,
2 s after) and writes its MP4 at 25 fps, 640 x 480, reporting render and encode times.
"""

from __future__ import annotations

import argparse
import io
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from cdp import Browser, env_with, find_browser, free_port  # noqa: E402

REGION = (slice(150, 650), slice(0, 640))


def _robot_pixels(png: bytes) -> int:
    from PIL import Image

    image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)
    return int((image[REGION].max(axis=2) < 80).sum())


def page(artifacts, shots: Path | None, value: float | None = None) -> None:
    port = free_port()
    started = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "stsopt.cli", "view", *artifacts, "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env_with(str(ROOT)))
    proc.stdout.readline()
    ready = time.monotonic() - started
    browser = Browser(find_browser(), 1000, 700)
    try:
        opened = time.monotonic()
        browser.open(f"http://127.0.0.1:{port}/")
        loaded = time.monotonic()
        while "ZMP" not in (browser.evaluate("document.body.innerText") or ""):  # the panel's readout
            time.sleep(0.05)
        panel = time.monotonic()
        while True:
            shot = time.monotonic()
            png = browser.screenshot()  # a screenshot waits for the next frame: seconds in software WebGL
            if _robot_pixels(png) > 3000:
                break
            if time.monotonic() - opened > 120:
                raise SystemExit("no robot on the canvas after 120 s")
        painted = time.monotonic()
        print(f"server ready {ready:.2f} s after the command; page loaded {loaded - opened:.2f} s, readout shown "
              f"{panel - opened:.2f} s, robot on the canvas {shot - opened:.2f}-{painted - opened:.2f} s after "
              f"opening it (the screenshot that showed it started and ended then; "
              f"{painted - started:.2f} s after the command); load {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
        if shots:
            browser.evaluate("document.querySelectorAll('[class*=Notification] button').forEach(b => b.click())")
            time.sleep(2.0)
            shots.mkdir(parents=True, exist_ok=True)
            (shots / "viewer_before.png").write_bytes(browser.screenshot())
            if value is None:  # the first slider (force, or time for recordings) to its end
                browser.evaluate("document.querySelector('[role=slider]').focus()")
                browser.key("End", 35)
            else:  # typed into the number box of the first slider
                browser.evaluate("(() => { const i = [...document.querySelectorAll('input')].find(i => "
                                 "i.type === 'text' && /^-?[0-9.]+$/.test(i.value)); i.focus(); i.select(); })()")
                browser.call("Input.insertText", text=f"{value:g}")
                browser.key("Enter", 13)
            time.sleep(3.0)
            (shots / "viewer_after.png").write_bytes(browser.screenshot())
            print(f"screenshots in {shots}/")
    finally:
        browser.close()
        proc.send_signal(2)
        proc.wait(timeout=20)


def video(artifact: str) -> None:
    from dataclasses import replace

    import stsopt
    from stsopt.sim import SimSettings, rollout
    from stsopt.view.video import rollout_video

    manifold = stsopt.load_manifold(artifact)
    settings = replace(SimSettings(), after_failure=1.0)
    t0 = time.perf_counter()
    result = rollout(manifold, 150.0, 4.0, settings, record=True)
    simulated = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        path, reason, stats = rollout_video(manifold, result, Path(tmp) / "rollout.mp4", settings)
        wall = time.perf_counter() - t0
    if path is None:
        raise SystemExit(reason)
    duration = result.series["t"][-1] - result.series["t"][0]
    print(f"{duration:.1f} s rollout (simulated in {simulated:.1f} s): {stats.frames} frames at 640 x 480 in "
          f"{wall:.1f} s ({stats.render_time:.1f} s rendering with captions, {stats.encode_time:.1f} s encoding), "
          f"{stats.size / 1e3:.0f} kB; load {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("artifacts", nargs="*", metavar="ARTIFACT")
    parser.add_argument("--shots", type=Path)
    parser.add_argument("--value", type=float, help="with --shots: set the first slider to this value (default: its end)")
    parser.add_argument("--video-of", metavar="ARTIFACT")
    args = parser.parse_args()
    if args.artifacts:
        if find_browser() is None:
            raise SystemExit("no Chromium: apt-get install chromium")
        page(args.artifacts, args.shots, args.value)
    if args.video_of:
        video(args.video_of)


if __name__ == "__main__":
    main()
