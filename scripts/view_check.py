"""Open a run's recording in the Rerun web viewer in headless Chromium, as a person would, and
write a screenshot of every step of its first trial to RUN_DIR/view/ (run by scripts/view_check.sh,
which checks and installs what it needs).

The viewer app comes from `rerun --serve-web`; the recording from a small local HTTP server, so
the viewer loads it as a file (paused at will, not following a live stream). The time cursor is
moved with the viewer's own shortcuts: Ctrl+Shift+Left (start of timeline), Space (play/pause),
Shift+Right (forward 1 s); each key is held over two rendered frames, since a software-rendered
frame is slow and a shorter press is lost. Slots lie at whole seconds of trial_time
(shared/viz.py), so whole-second steps from the start land on them.
"""

from __future__ import annotations

import argparse
import functools
import http.server
import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from urllib.parse import quote

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from shared.viz import trial_time  # noqa: E402
from singulate.launcher import free_port, port_open, rerun_executable  # noqa: E402

CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-quic", "--no-first-run"]
MOTION_S = 5.0   # where in a push's execute slot its "moving" screenshot is taken
VIEWPORT = {"width": 1600, "height": 900}
TIME_FIELD = (400, 765)   # the time cursor's text field in that viewport, as a rule (see _time_field)


class _CorsHandler(http.server.SimpleHTTPRequestHandler):
    def end_headers(self) -> None:
        self.send_header("Access-Control-Allow-Origin", "*")   # the viewer page lies on another port
        super().end_headers()

    def log_message(self, *args: object) -> None:
        pass


def steps(pushes: int, first_step: int = 0) -> list[tuple[str, float]]:
    """(file name, trial_time) of every step, numbered in order: the start (its frame and check,
    the first push's ranking and plan), then per push its motion, the frame after it, the
    check, and the next push's ranking and plan; the last push's block ends with ``end``."""
    out: list[tuple[str, float]] = []
    for done in range(pushes + 1):
        step, label = first_step + done, f"push{done}" if done else "start"
        if done:
            out.append((f"push{done}-motion", trial_time(step, "execute", MOTION_S)))
        out += [(f"{label}-frame", trial_time(step, "perceive")), (f"{label}-check", trial_time(step, "check"))]
        if done < pushes:
            out += [(f"push{done + 1}-{phase}", trial_time(step, phase)) for phase in ("rank", "plan")]
        else:
            out.append(("end", trial_time(step, "plan")))
    return [(f"{k:02d}-{name}", at) for k, (name, at) in enumerate(out)]


def _frames(page, n: int = 2) -> None:
    """Wait until the page has rendered ``n`` more frames."""
    page.evaluate("(n) => new Promise(done => { let left = n; const tick = () => "
                  "(--left > 0 ? requestAnimationFrame(tick) : done()); requestAnimationFrame(tick); })", n)


def _press(page, chord: str, times: int = 1) -> None:
    """Press a chord ("Shift+ArrowRight") ``times`` times, each held over two rendered frames."""
    keys = chord.split("+") if chord != " " else [" "]
    for _ in range(times):
        for key in keys:
            page.keyboard.down(key)
        _frames(page)
        for key in reversed(keys):
            page.keyboard.up(key)
        _frames(page)


def _time_field(page) -> tuple[int, int]:
    """Where the time panel's cursor field is: the panel's height varies, so it is found on the
    page, as the box whose top and bottom borders (uniform grey lines, x 300-490, white on either
    side) stand 15-30 px apart; TIME_FIELD if none is found."""
    import io

    import numpy as np
    from PIL import Image

    grey = np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("L")).astype(int)
    box = grey[:, 300:490]
    rows = [y for y in range(300, grey.shape[0]) if grey[y, 290] > 250 and grey[y, 510] > 250
            and box[y].min() >= 210 and box[y].mean() < 236]
    for top in rows:
        bottom = next((y for y in rows if 15 <= y - top <= 30), None)
        if bottom is not None:
            return TIME_FIELD[0], (top + bottom) // 2
    return TIME_FIELD


def _set_time(page, seconds: float) -> None:
    """Type the time into the time panel's cursor field."""
    page.mouse.dblclick(*_time_field(page))
    _frames(page)
    page.keyboard.press("Control+a")
    page.keyboard.type(f"{seconds:g}s", delay=50)
    page.keyboard.press("Enter")
    _frames(page, 3)


def shoot(run_dir: Path, load_s: float, settle_s: float, last_only: bool = False) -> list[Path]:
    from playwright.sync_api import sync_playwright

    recording = run_dir / "recording.rrd"
    lines = [json.loads(x) for x in (run_dir / "results.jsonl").read_text().splitlines() if x.strip()]
    if not lines:
        raise SystemExit(f"{run_dir}/results.jsonl holds no trial")
    out = run_dir / "view"
    out.mkdir(exist_ok=True)
    files = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(_CorsHandler, directory=str(run_dir)))
    threading.Thread(target=files.serve_forever, daemon=True).start()
    web_port = free_port()
    viewer = subprocess.Popen([rerun_executable(), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port",
                               str(web_port), "--port", str(free_port())], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    written: list[Path] = []
    try:
        deadline = time.monotonic() + 60
        while not port_open(web_port):
            if time.monotonic() > deadline or viewer.poll() is not None:
                raise SystemExit("rerun --serve-web did not start")
            time.sleep(0.2)
        source = f"http://127.0.0.1:{files.server_address[1]}/{recording.name}"
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS, headless=True)
            page = browser.new_page(viewport=VIEWPORT)
            began = time.monotonic()
            page.goto(f"http://127.0.0.1:{web_port}/?url={quote(source, safe='')}")
            page.wait_for_function("window._handle !== undefined", timeout=120_000)
            time.sleep(load_s)   # the app, then the file: a software rasteriser takes tens of seconds
            _press(page, " ")    # it plays a file on open: pause
            todo = steps(int(lines[0]["pushes"]))
            for name, at in todo[-1:] if last_only else todo:
                _set_time(page, at)
                time.sleep(settle_s)
                _frames(page)
                path = out / f"{name}.png"
                page.screenshot(path=str(path))
                written.append(path)
                print(f"{time.monotonic() - began:6.1f} s  {path}", flush=True)
            browser.close()
    finally:
        viewer.terminate()
        viewer.wait(timeout=10)
        files.shutdown()
    return written


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--load-s", type=float, default=30.0, help="wait for the viewer to load the recording")
    parser.add_argument("--settle-s", type=float, default=2.0, help="wait after each step before the screenshot")
    parser.add_argument("--last-only", action="store_true", help="only the last step: the trial's final state")
    args = parser.parse_args()
    for needed in ("recording.rrd", "results.jsonl"):
        if not (args.run_dir / needed).is_file():
            raise SystemExit(f"{args.run_dir} has no {needed}: give a run directory of singulate trial or bench")
    written = shoot(args.run_dir, args.load_s, args.settle_s, args.last_only)
    print(f"{len(written)} screenshots in {args.run_dir / 'view'}")


if __name__ == "__main__":
    main()
