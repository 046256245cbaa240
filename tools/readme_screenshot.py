"""Retake the README's picture of the workbench (``assets/docs/workbench.png``) as a user first sees it.

Serves the shipped default policy on the tile ``serve`` starts with, opens it in headless Chromium (Debian's
``/usr/bin/chromium``, installed by ``bash tools/setup.sh --test``) at 1400 x 900, lets the first ``--episodes``
episodes run, pauses ``--at-s`` seconds into the next one, closes viser's software-WebGL notice and takes the
screenshot. It prints each episode's outcome, for the caption::

    MUJOCO_GL=osmesa .venv/bin/python tools/readme_screenshot.py [--out assets/docs/workbench.png]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time

import workbench  # noqa: F401  (before mujoco: sets the GL backend)
from workbench.utils.browser import CHROMIUM, CHROMIUM_FLAGS
from workbench.utils.hardware import keep_freed_memory


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="assets/docs/workbench.png")
    ap.add_argument("--episodes", type=int, default=5, help="episodes to let run before the picture")
    ap.add_argument("--at-s", type=float, default=2.1, help="pause this far into the next episode (s)")
    ap.add_argument("--timeout-s", type=float, default=900.0)
    args = ap.parse_args(argv)
    keep_freed_memory()
    from playwright.sync_api import sync_playwright

    from workbench.app import Workbench, resolve_policy
    from workbench.server.bridge import Pause

    wb = Workbench(resolve_policy(None), port=0).start()
    try:
        print(f"policy: {wb.bridge.snapshot().policy.label}")
        with sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(tempfile.mkdtemp(prefix="chromium-"), executable_path=CHROMIUM,
                                                       headless=True, args=list(CHROMIUM_FLAGS),
                                                       viewport={"width": 1400, "height": 900})
            page = ctx.new_page()
            page.set_default_timeout(120_000)
            page.goto(wb.url)
            start, seen = time.time(), 0
            while True:
                snap = wb.bridge.snapshot()
                if snap.episodes_done != seen:
                    seen = snap.episodes_done
                    print(f"episode {seen}: {(snap.last_outcome or {}).get('label')}")
                if snap.episodes_done >= args.episodes and snap.episode.time_s >= args.at_s:
                    wb.bridge.submit(Pause(True)).result(timeout=10)
                    break
                if time.time() - start > args.timeout_s:
                    print(f"gave up after {args.timeout_s:.0f} s ({seen} episodes)", file=sys.stderr)
                    return 1
                time.sleep(0.02)
            snap = wb.bridge.snapshot()
            print(f"paused {snap.episode.time_s:.2f} s into episode {snap.episodes_done + 1}; "
                  f"{snap.successes} of {snap.episodes_done} successful")
            for _ in range(3):  # viser's notice that WebGL runs in software covers the scene's corner
                notices = page.locator(".mantine-Notification-root").filter(has_text="Software WebGL")
                if notices.count() == 0:
                    break
                notices.first.locator("button").first.click()
                time.sleep(1.0)
            time.sleep(4.0)  # a still scene lets software WebGL settle
            page.screenshot(path=args.out, timeout=120_000)
            ctx.close()
        print(f"wrote {args.out}")
        return 0
    finally:
        wb.stop()


if __name__ == "__main__":
    sys.exit(main())
