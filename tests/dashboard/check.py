#!/usr/bin/env python3
"""Loads the edge's dashboard in headless Chromium and reports what it shows.

Usage: check.py URL --uavs N --targets M [--event NAME ...] [--screenshot PNG]

Waits (up to --timeout seconds) until the page has drawn N UAV markers and
M target markers, the event list holds every --event, the server-sent event
stream has delivered (the badge reads "live") and the page has drawn at
least --updates documents (the first from /api/state, the rest pushed).
Prints one JSON object: the marker counts, the event names listed, the
badge, and every console error, page error and failed request seen. Exits 0
when the page was read (the caller asserts on the JSON), 2 when Chromium or
Playwright is missing.

Chromium is Debian's (/usr/bin/chromium, or $CHROMIUM); Playwright drives it
over the DevTools protocol, so no browser is downloaded.
"""

import argparse
import json
import os
import shutil
import sys


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("url")
    ap.add_argument("--uavs", type=int, required=True)
    ap.add_argument("--targets", type=int, required=True)
    ap.add_argument("--event", action="append", default=[])
    ap.add_argument("--updates", type=int, default=3)
    ap.add_argument("--screenshot")
    ap.add_argument("--timeout", type=float, default=30.0)
    a = ap.parse_args()

    chromium = os.environ.get("CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
    if not os.path.exists(chromium):
        print(f"no Chromium at {chromium}: run deploy/setup.sh (Debian package chromium)", file=sys.stderr)
        return 2
    try:
        from playwright.sync_api import sync_playwright, TimeoutError as Timeout
    except ImportError:
        print("no playwright in this Python: run deploy/setup.sh", file=sys.stderr)
        return 2

    problems = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, headless=True, args=["--no-sandbox", "--disable-dev-shm-usage"])
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.on("console", lambda m: m.type == "error" and problems.append(f"console: {m.text}"))
        page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
        page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url} {r.failure}"))
        page.on("response", lambda r: r.status >= 400 and problems.append(f"HTTP {r.status}: {r.url}"))
        page.goto(a.url, wait_until="load")
        wanted = json.dumps({"uavs": a.uavs, "targets": a.targets, "events": a.event, "updates": a.updates})
        ready = True
        try:
            page.wait_for_function(
                """(w) => {
                  const n = (q) => document.querySelectorAll(q).length;
                  const names = [...document.querySelectorAll('#events li')].map((li) => li.dataset.event);
                  return n('#map .uav-marker') === w.uavs && n('#map .target-marker') === w.targets
                    && w.events.every((e) => names.includes(e))
                    && document.getElementById('connection').textContent === 'live'
                    && Number(document.body.dataset.updates || 0) >= w.updates;
                }""",
                arg=json.loads(wanted),
                timeout=a.timeout * 1000,
            )
        except Timeout:
            ready = False
        seen = page.evaluate(
            """() => ({
              uav_markers: [...document.querySelectorAll('#map .uav-marker')].map((g) => Number(g.dataset.uav)),
              target_markers: [...document.querySelectorAll('#map .target-marker')].map((g) => Number(g.dataset.target)),
              links: document.querySelectorAll('#map .link').length,
              events: [...document.querySelectorAll('#events li')].map((li) => li.dataset.event),
              badge: document.getElementById('connection').textContent,
              uav_rows: document.querySelectorAll('#uavs tbody tr').length,
              target_rows: [...document.querySelectorAll('#targets tbody tr')].map((tr) => [...tr.cells].map((td) => td.textContent)),
              latency_count: Number(document.getElementById('lat-count').textContent),
              updates: Number(document.body.dataset.updates || 0),
            })"""
        )
        if a.screenshot:
            page.screenshot(path=a.screenshot, full_page=True)
        # What the page did while the fleet ran; closing the browser ends
        # the event stream, which is not the page's fault.
        seen["problems"] = list(problems)
        browser.close()
    seen["ready"] = ready
    print(json.dumps(seen))
    return 0


if __name__ == "__main__":
    sys.exit(main())
