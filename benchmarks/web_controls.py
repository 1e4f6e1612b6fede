"""How long a control of the live page (swarm web) takes, from the click to its acknowledgement.

A swarm run (``swarm run --web``) is shown in headless Chromium, as a user's browser shows it,
while it trains; the page's "inject" button is clicked ``--clicks`` times (agent k mod N made
cooperative, which every run accepts), a random 0.3 to 1.3 s apart so the clicks land in every
phase of the page's work. A click is a real mouse event at the button (no Playwright waits); its
latency runs from just before the event is sent to the moment the coordinator's answer is in the
page's answer box (seen by a MutationObserver, on the same clock). Printed per click: the
latency and its parts: the click waiting for the page to handle it (input queued behind the
page's own work), the page sending the request, the HTTP request itself (the browser's Resource
Timing of ``/api/inject``: the server and the coordinator), the answer reaching the answer box;
then the median, p95 and max of each.

    python benchmarks/web_controls.py [--agents 3] [--steps 15] [--clicks 12]

Target (issue 46): click to acknowledgement <= 300 ms.
"""

from __future__ import annotations

import argparse
import random
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SWARM = [sys.executable, "-m", "consensus_swarm"]

WATCH = """() => {
  window.bench = { handled: null, acked: null };
  const box = document.getElementById('answer');
  new MutationObserver(() => {
    if (window.bench.acked === null && box.textContent !== '...' && box.textContent !== '')
      window.bench.acked = performance.timeOrigin + performance.now();
  }).observe(box, { childList: true, characterData: true, subtree: true });
  document.getElementById('inject-button').addEventListener('click', () => {
    window.bench.handled = performance.timeOrigin + performance.now(); }, { capture: true });
}"""

ARM = """() => { window.bench.handled = null; window.bench.acked = null;
  document.getElementById('answer').textContent = ''; performance.clearResourceTimings(); }"""


def stats(values: list[float]) -> str:
    values = sorted(values)
    return (f"median {statistics.median(values):.0f} ms, p95 {values[int(0.95 * (len(values) - 1))]:.0f} ms, "
            f"max {values[-1]:.0f} ms")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agents", type=int, default=3)
    parser.add_argument("--steps", type=int, default=15)
    parser.add_argument("--episodes", type=int, default=2000, help="enough that the run outlasts the clicks")
    parser.add_argument("--clicks", type=int, default=12)
    parser.add_argument("--warmup", type=float, default=10.0, help="seconds of training shown before the first click")
    parser.add_argument("--seed", type=int, default=0, help="of the clicks' spacing")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    rng = random.Random(args.seed)
    with tempfile.TemporaryDirectory(prefix="bench-controls-") as tmp:
        out = Path(tmp) / "run"
        proc = subprocess.Popen([*SWARM, "run", "--out", str(out), "--agents", str(args.agents), "--episodes",
                                 str(args.episodes), "--steps", str(args.steps), "--seed", "1", "--no-progress", "--web"],
                                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        try:
            url = next((m.group(0) for line in proc.stdout if (m := re.search(r"http://\S+", line))), None)
            assert url, "no URL line"
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
                page = browser.new_page(viewport={"width": 1400, "height": 1000})
                page.goto(url)
                page.wait_for_function("window.swarmState && window.swarmState.status.running === true", timeout=120000)
                page.select_option("#inject-behaviour", "cooperative")
                page.evaluate(WATCH)
                time.sleep(args.warmup)
                rows = []
                for k in range(args.clicks):
                    page.select_option("#inject-agent", str(k % args.agents))
                    box = page.locator("#inject-button").bounding_box()
                    page.evaluate(ARM)
                    time.sleep(rng.uniform(0.3, 1.3))
                    sent = time.time() * 1000
                    page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
                    page.wait_for_function("window.bench.acked !== null", timeout=60000)
                    got = page.evaluate("""() => { const r = performance.getEntriesByType('resource')
                        .filter((e) => e.name.includes('/api/inject')).pop();
                      return { ...window.bench, http: r ? r.responseEnd - r.startTime : null,
                               start: r ? performance.timeOrigin + r.startTime : null,
                               end: r ? performance.timeOrigin + r.responseEnd : null,
                               answer: document.getElementById('answer').textContent,
                               episodes: window.swarmState.episodes.length }; }""")
                    total, queued = got["acked"] - sent, got["handled"] - sent
                    before, after = got["start"] - got["handled"], got["acked"] - got["end"]
                    rows.append((total, got["http"], queued, before, after))
                    print(f"click {k + 1:2d} at episode {got['episodes']:4d}: {total:5.0f} ms to the answer (the click "
                          f"waited {queued:.0f} ms for the page, {before:.0f} ms to send, HTTP {got['http']:.0f} ms, "
                          f"{after:.0f} ms to show): {got['answer']}", flush=True)
                cost = page.evaluate("window.swarmPlots ? window.swarmPlots.cost : null")  # (null: a page without the counter)
                browser.close()
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    print(f"{args.agents} agents, {args.steps} steps per episode, {args.clicks} clicks")
    print(f"click to acknowledgement: {stats([r[0] for r in rows])} (target <= 300 ms)")
    if cost is not None:
        print(f"(the page's last redraw of its plots took {cost:.0f} ms)")
    print(f"  the click waiting for the page: {stats([r[2] for r in rows])}")
    print(f"  the page sending the request: {stats([r[3] for r in rows])}")
    print(f"  the HTTP request (the control itself): {stats([r[1] for r in rows])}")
    print(f"  the answer reaching the page's answer box: {stats([r[4] for r in rows])}")


if __name__ == "__main__":
    main()
