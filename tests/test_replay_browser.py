"""The HTML replay in headless Chromium (Debian's ``chromium``, driven by Playwright).

Skipped only where Chromium or the Playwright package is absent; ``.ci/run``
installs both, so CI runs these. Playwright's own browser download is never
used: the system Chromium is launched by path.
"""

from __future__ import annotations

import io
import os
import shutil
import time

import numpy as np
import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
if CHROMIUM is None:
    pytest.skip("no chromium executable on PATH (Debian: apt-get install chromium)",
                allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package is not installed "
                               "(pip install -e '.[dev]')")
Image = pytest.importorskip("PIL.Image")

from swarm_env import evaluate  # noqa: E402

ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def _replay(tmp_path, scenario: str, **overrides) -> tuple[str, dict]:
    out = evaluate.play_episode("paper", scenario, 0, overrides=overrides, replay=True)
    path = str(tmp_path / f"{scenario}.html")
    evaluate.write_replays([out], path)
    return path, out.record


def _open(browser, path: str):
    page = browser.new_page(viewport={"width": 900, "height": 700})
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    # Any request that leaves the file would fail offline: record them all.
    requests: list[str] = []
    page.on("request", lambda r: requests.append(r.url))
    t0 = time.perf_counter()
    page.goto("file://" + path)
    page.wait_for_function("window.replay !== undefined", timeout=10_000)
    return page, errors, requests, time.perf_counter() - t0


def _pixels(page, selector: str) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(page.locator(selector).screenshot())).convert("RGB"), float)


def _changed(a: np.ndarray, b: np.ndarray) -> int:
    """Pixels that differ clearly (by more than 30 in some channel) between two pictures."""
    return int((np.abs(a - b).max(axis=2) > 30).sum())


def test_replay_plays_in_headless_chromium(browser, tmp_path):
    path, rec = _replay(tmp_path, "small-sphere")
    assert rec["outcome"] == "formed"
    page, errors, requests, _ = _open(browser, path)
    n = page.evaluate("window.replay.nFrames")
    assert n > 10
    page.locator("#slider").fill(str(n // 4))  # mid-formation
    mid = _pixels(page, "#view")
    # Not blank: the shape, ARs, links and paths give a varied picture.
    assert mid.std() > 10.0
    assert len(np.unique(mid.reshape(-1, 3), axis=0)) > 50
    # Moving the slider changes the picture (ARs deploy, paths grow).
    page.locator("#slider").fill(str(n - 1))
    assert page.evaluate("window.replay.frame()") == n - 1
    end = _pixels(page, "#view")
    assert _changed(end, mid) > 300
    # Orbiting with the mouse changes it too.
    box = page.locator("#view").bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] / 2 + 120, box["y"] + box["height"] / 2 + 30, steps=5)
    page.mouse.up()
    assert _changed(_pixels(page, "#view"), end) > 1000
    # The chart shows the final coverage: in its readout, and its coverage line ends there.
    final = rec["coverage"]
    assert f"coverage {final:.3f}" in page.locator("#chart-readout").inner_text()
    assert page.evaluate("window.replay.data.final.coverage") == pytest.approx(final, abs=1e-9)
    # The coverage line's last point is drawn (the cursor, gray, is moved off it first).
    page.locator("#slider").fill("0")
    x, y = page.evaluate("window.replay.chartPoint(window.replay.chartLength - 1)")
    rgb = page.evaluate(f"""(() => {{
        const c = document.getElementById('chart'); const d = c.getContext('2d')
            .getImageData({int(x)} - 3, {int(y)} - 3, 6, 6).data; return Array.from(d); }})()""")
    px = np.asarray(rgb, float).reshape(-1, 4)[:, :3]
    # The coverage line is blue (#1f77b4), antialiased: blue well above red. White, the gray
    # grid and cursor, and the orange connected-fraction line all fail this.
    assert (px[:, 2] - px[:, 0] > 40).any(), px
    # Play advances the frame.
    page.locator("#slider").fill("0")
    page.locator("#play").click()
    page.wait_for_function("window.replay.frame() > 3", timeout=5_000)
    page.locator("#play").click()
    assert not page.evaluate("window.replay.isPlaying()")
    assert errors == []
    assert all(u.startswith(("file://", "data:")) for u in requests), requests
    page.close()


def test_paper_sphere_replay_is_small_and_opens_fast(browser, tmp_path):
    path, _ = _replay(tmp_path, "paper-sphere")
    assert os.path.getsize(path) < 10_000_000
    page, errors, _, seconds = _open(browser, path)
    assert seconds < 3.0
    assert errors == []
    page.close()
