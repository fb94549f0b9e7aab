"""The documentation: every Python block of README.md and docs/ runs, every example runs, the site
builds with ``mkdocs build --strict``, and its generated tables match the code.

Each ```python block is its own test, named ``FILE:LINE`` (``pytest tests/test_docs.py -v`` lists
them); blocks in other languages (bash, text) are not run. A block runs in a fresh namespace in a
temporary working directory, so it may write files.
"""

from __future__ import annotations

import dataclasses
import functools
import html
import http.server
import os
import re
import runpy
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC_FILES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```\s*$", re.MULTILINE | re.DOTALL)
# Examples that need packages the pinned environment does not install, with the reason; each is
# skipped unless all its modules import.
_TORCHRL = ("TorchRL and BenchMARL are not part of the pinned environment (pip install torchrl "
            "benchmarl)")
OPTIONAL = {
    "torchrl_mappo_state.py": (("torchrl", "benchmarl"), _TORCHRL),
    "torchrl_events.py": (("torchrl",), _TORCHRL),
    "supersuit_sb3.py": (("supersuit", "stable_baselines3"),
                         "SuperSuit is not part of the pinned environment (pip install supersuit)"),
}


def _blocks() -> list:
    out = []
    for path in DOC_FILES:
        text = path.read_text()
        for m in FENCE.finditer(text):
            if m[1] != "python":
                continue
            line = text.count("\n", 0, m.start()) + 1
            rel = path.relative_to(ROOT).as_posix()
            out.append(pytest.param(m[2], id=f"{rel}:{line}"))
    return out


BLOCKS = _blocks()


def test_the_docs_have_python_blocks():
    ids = [b.id for b in BLOCKS]
    assert any(i.startswith("README.md:") for i in ids) and len(ids) >= 15, ids


@pytest.mark.parametrize("code", BLOCKS)
def test_docs_python_block_runs(code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    t0 = time.perf_counter()
    exec(compile(code, "<docs block>", "exec"), {"__name__": "__docs__"})
    assert time.perf_counter() - t0 < 30, "a docs block should finish in seconds: use a smaller config"


EXAMPLES = sorted((ROOT / "examples").glob("*.py"))


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs(path, tmp_path, monkeypatch):
    if path.name in OPTIONAL:
        modules, reason = OPTIONAL[path.name]
        for module in modules:
            pytest.importorskip(module, reason=reason)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", [str(path)])
    runpy.run_path(str(path), run_name="__main__")


def test_readme_fits_on_a_screen_and_keeps_the_two_commands():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 200
    assert "make evaluate" in readme and "make test" in readme


def test_docs_hold_no_model_replay_or_large_image():
    tracked = subprocess.run(["git", "ls-files", "docs"], cwd=ROOT, capture_output=True, text=True)
    if tracked.returncode != 0:
        pytest.skip("not a git checkout")
    files = [ROOT / p for p in tracked.stdout.splitlines()]
    assert files
    for p in files:
        if not p.is_file():  # deleted in the work tree, not yet committed
            continue
        assert p.suffix not in (".zip", ".pt", ".pth", ".ckpt", ".html"), p
        if p.suffix in (".png", ".gif", ".jpg", ".jpeg", ".svg", ".webp"):
            assert p.stat().st_size < 500 * 1024, f"{p} is over 500 KB"


# ------------------------------------------------------------------------------ the site
@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    pytest.importorskip("mkdocs", reason="mkdocs is in the dev extra (pip install -e '.[dev]')")
    out = tmp_path_factory.mktemp("site")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}  # mkdocs-material's banner about its successor
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-4000:]
    warnings = [line for line in log.splitlines() if "WARNING" in line]
    assert not warnings, "\n".join(warnings)
    return out


def _text(site: Path, page: str) -> str:
    text = re.sub(r"<[^>]+>", "", (site / page / "index.html").read_text())
    return " ".join(html.unescape(text).split())


def test_the_configuration_page_lists_every_swarmconfig_field(site):
    from swarm_env.config import SwarmConfig

    text = _text(site, "configuration")
    for f in dataclasses.fields(SwarmConfig):
        assert f.name in text, f.name
        doc = " ".join(f.metadata["doc"].split())
        assert doc[:40] in text, (f.name, doc[:40])


def test_the_observation_page_matches_the_schema_and_the_state(site):
    from swarm_env.engine.state import STATE_COLUMNS
    from swarm_env.schema import CLOSE_FLAG, OBS_SCHEMA, SELF

    text = _text(site, "observations")
    for f in OBS_SCHEMA:
        assert f.key in text and all(c.name in text for c in f.columns), f.key
    for name, _ in STATE_COLUMNS:
        assert name in text, name
    for enum in (SELF, CLOSE_FLAG):
        assert all(f"{m.name} = {int(m)}" in text for m in enum)


def test_the_evaluate_page_lists_every_option(site):
    from swarm_env.evaluate.options import build_parser

    text = _text(site, "evaluate")
    for action in build_parser()._actions:
        for flag in action.option_strings:
            if flag not in ("-h", "--help"):
                assert flag in text, flag


def test_the_benchmarks_page_shows_the_json_figures_and_their_commands(site):
    import json

    text = _text(site, "benchmarks")
    vector = json.loads((ROOT / "docs" / "bench_vector.json").read_text())
    for row in vector["vector"]:
        assert f"{row['agent_steps_per_s']:,.0f}" in text
    env = json.loads((ROOT / "docs" / "bench_env.json").read_text())
    assert all(f"{row['env_steps_per_s']:,.1f}" in text for row in env["swarm"])
    for script in ("bench_env.py", "bench_vector.py --ceiling", "bench_scale.py", "bench_train.py",
                   "bench_sweep.py", "bench_paper_episode.py", "bench_render.py", "coverage_accuracy.py"):
        assert f"python benchmarks/{script}" in text, script
    assert "AMD EPYC" in text


def test_the_replays_are_built_into_the_site(site):
    from swarm_env.models import model_names

    replays = sorted(p.name for p in (site / "episodes").glob("*.html"))
    assert replays == ["failures.html", "paper-sphere.html", "shape-change.html"]
    text = _text(site, "models")
    assert all(name in text for name in model_names())


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def served(site):
    handler = functools.partial(_QuietHandler, directory=str(site))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args) -> None:  # no request log on stderr
        pass


@pytest.mark.skipif(CHROMIUM is None,
                    reason="no chromium executable on PATH (Debian: apt-get install chromium)")
@pytest.mark.parametrize("page", ["", "configuration/", "observations/", "benchmarks/"])
def test_built_pages_open_in_chromium_without_console_errors(served, page):
    sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package is not installed")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            tab = browser.new_page()
            errors: list[str] = []
            tab.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            tab.on("pageerror", lambda e: errors.append(str(e)))
            outside: list[str] = []
            tab.on("request", lambda r: outside.append(r.url) if not r.url.startswith(served) else None)
            response = tab.goto(f"{served}/{page}")
            assert response is not None and response.ok
            tab.wait_for_load_state("networkidle")
            assert tab.title() and tab.locator("article h1").count() == 1
            if page == "configuration/":
                from swarm_env.config import SwarmConfig

                cells = tab.locator("article table td:first-child code").all_inner_texts()
                assert [f.name for f in dataclasses.fields(SwarmConfig)] == cells
            assert not errors, errors
            assert not outside, outside
        finally:
            browser.close()


def test_make_docs_builds_strictly_into_site():
    make = (ROOT / "Makefile").read_text()
    assert "mkdocs build --strict" in make[make.index("\ndocs:"):]
    assert "site/" in (ROOT / ".gitignore").read_text().splitlines()
    assert os.path.isfile(ROOT / "mkdocs.yml")
