"""`stsopt view` in a real browser: headless Chromium loads the page, a slider is moved, the picture changes.

Skips (with the reason) only when no Chromium is installed; `.ci/run` installs Debian's `chromium`.
Set STSOPT_VIEW_SHOTS=DIR to keep the screenshots (docs/img/viewer_*.png come from there).
"""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from cdp import Browser, env_with, find_browser, free_port

ROOT = Path(__file__).resolve().parent.parent
BROWSER = find_browser()
pytestmark = pytest.mark.skipif(BROWSER is None, reason="no Chromium found (chromium, chromium-browser, "
                                "google-chrome): install Debian's chromium to run the browser test")
#: window [px]; the GUI panel sits on the right, the notification top left: the robot is looked for in
#: the canvas region left of the panel
WIDTH, HEIGHT = 1000, 700
REGION = (slice(150, 650), slice(0, 640))  # rows, columns


def pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def robot_pixels(image: np.ndarray) -> int:
    """Dark pixels (every channel below 80) in the canvas region: Talos' black and dark grey covers,
    not the white background, the light grid or the band."""
    return int((image[REGION].max(axis=2) < 80).sum())


def changed_pixels(a: np.ndarray, b: np.ndarray) -> int:
    return int((np.abs(a[REGION] - b[REGION]).max(axis=2) > 40).sum())


@pytest.fixture
def server(tmp_path, small_artifact):
    """`stsopt view` of the small functional artifact on a free port; stopped with Ctrl-C (SIGINT)."""
    port = free_port()
    started = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "stsopt.cli", "view", str(small_artifact), "--port", str(port),
                             "--force", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env_with(str(ROOT)))
    line = proc.stdout.readline()
    assert f"http://127.0.0.1:{port}/" in line, (line, proc.stderr.read() if proc.poll() is not None else "")
    yield {"url": f"http://127.0.0.1:{port}/", "started": started, "ready": time.monotonic() - started,
           "proc": proc}
    if proc.poll() is None:
        proc.kill()
        proc.wait()


def test_the_page_shows_the_robot_and_the_slider_moves_it(server):
    shots = os.environ.get("STSOPT_VIEW_SHOTS")
    browser = Browser(BROWSER, WIDTH, HEIGHT)
    try:
        opened = time.monotonic()
        browser.open(server["url"])
        first = None
        deadline = opened + 60
        while time.monotonic() < deadline:  # first paint of the robot: poll screenshots
            image = pixels(browser.screenshot())
            if robot_pixels(image) > 3000:
                first = time.monotonic()
                break
            time.sleep(0.25)
        text = browser.evaluate("document.body.innerText") or ""
        assert first is not None, f"no robot on the canvas after 60 s; page text: {text[:300]!r}"
        print(f"\n[view] server ready {server['ready']:.2f} s after the command; robot painted "
              f"{first - opened:.2f} s after opening the page, {first - server['started']:.2f} s after the command")
        browser.evaluate("document.querySelectorAll('.mantine-Notification-closeButton, "
                         "[class*=Notification] button').forEach(b => b.click())")  # software-WebGL notice
        for _ in range(40):  # the readout of the initial force
            text = browser.evaluate("document.body.innerText") or ""
            if "f = 0 N" in text:
                break
            time.sleep(0.25)
        assert "stsopt view" in text and "f = 0 N" in text and "ZMP" in text, text[:500]
        settled = time.monotonic() + 30  # meshes decode asynchronously: a loaded machine paints them late
        before = pixels(png_before := browser.screenshot())
        while True:
            time.sleep(0.5)
            still = pixels(png_still := browser.screenshot())
            if changed_pixels(before, still) < 200 or time.monotonic() > settled:
                break
            before, png_before = still, png_still
        assert changed_pixels(before, still) < 200, "the picture still changes without any input after 30 s"
        assert robot_pixels(before) > 3000

        focused = browser.evaluate("(() => { const s = document.querySelector('[role=slider]'); if (!s) return null; "
                                   "s.focus(); return s.getAttribute('aria-valuemax'); })()")
        assert focused == "200", focused  # the force slider, 0..f_max
        browser.key("End", 35)  # the slider to f_max, as a user's keyboard would
        for _ in range(40):
            text = browser.evaluate("document.body.innerText") or ""
            if "f = 200 N" in text:
                break
            time.sleep(0.25)
        assert "s = 1.000" in text and "f = 200 N" in text, text[:500]
        moved = time.monotonic() + 30
        while True:  # the new posture's first paint
            time.sleep(0.5)
            after = pixels(png_after := browser.screenshot())
            changed = changed_pixels(before, after)
            if changed > 1500 or time.monotonic() > moved:
                break
        print(f"[view] {changed} of {before[REGION].shape[0] * before[REGION].shape[1]} canvas pixels changed "
              f"after the slider moved")
        assert changed > 1500, changed
        assert robot_pixels(after) > 3000
        if shots:
            Path(shots).mkdir(parents=True, exist_ok=True)
            (Path(shots) / "viewer_f0.png").write_bytes(png_before)
            (Path(shots) / "viewer_f200.png").write_bytes(png_after)
    finally:
        browser.close()
    proc = server["proc"]
    proc.send_signal(signal.SIGINT)  # Ctrl-C
    assert proc.wait(timeout=20) == 0
    err = proc.stderr.read()
    assert "[view] stopped" in err and "Traceback" not in err, err
