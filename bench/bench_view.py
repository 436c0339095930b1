"""Size and opening time of `oar view`'s page for a real-size scan: `oar predict --yaw` at several yaws on the
50-object generated scan of `bench/evaluate.py predict`, then `oar view`, then the page opened in headless
Chromium (from file://, the network refused) until its 3D canvas is drawn.

Usage (from the repository root):
    python bench/bench_view.py [--checkpoint CKPT] [--scan SCAN_DIR] [--yaws 0,45,90,135,180,225,270,315]
        [--repeats 3]
Without --checkpoint an untrained model is used: every score of an untrained model lies near 0.5, the most rows
above the page's default threshold, and the file's size does not depend on the scores.
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from evaluate import largest_generated_scan, untrained_predict_checkpoint


def open_seconds(html: Path, repeats: int) -> list[float]:
    """Seconds from navigation to the page's drawn canvas, one fresh page each time."""
    from playwright.sync_api import sync_playwright

    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
             "--disable-component-update", "--disable-sync", "--no-first-run"]
    out = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium", args=flags)
        for _ in range(repeats):
            context = browser.new_context(viewport={"width": 1280, "height": 800})
            context.route("**/*", lambda r: r.continue_() if r.request.url.startswith("file://") else r.abort())
            page = context.new_page()
            t0 = time.perf_counter()
            page.goto(html.resolve().as_uri())
            page.wait_for_selector("body[data-ready='1'] #plot canvas")
            page.evaluate("() => new Promise(requestAnimationFrame)")
            out.append(time.perf_counter() - t0)
            context.close()
        browser.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--checkpoint", default=None)
    ap.add_argument("--scan", default=None)
    ap.add_argument("--yaws", default="0,45,90,135,180,225,270,315")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()

    from pipelines.predict_scan import PredictConfig
    from pipelines.predict_scan import run as predict
    from pipelines.view import ViewConfig
    from pipelines.view import run as view

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        scan = Path(args.scan) if args.scan else largest_generated_scan(tmp / "samples")
        ck = args.checkpoint or str(untrained_predict_checkpoint(tmp / "untrained.pt"))
        res = predict(PredictConfig(checkpoint=ck, scan=str(scan), out=str(tmp / "p"), yaw=args.yaws,
                                    progress=False))
        page = view(ViewConfig(input=str(tmp / "p"), out=str(tmp / "view.html")))
        print(f"scan {scan.name}: {res['n_objects']} objects, {len(res['frames'])} yaws")
        print(f"view.html: {page['bytes'] / 1e6:.2f} MB ({page['bytes']} bytes)")
        seconds = open_seconds(Path(page["html"]), args.repeats)
        print(f"opened and drawn in headless Chromium: median {statistics.median(seconds):.2f} s "
              f"(runs: {', '.join(f'{s:.2f}' for s in seconds)})")


if __name__ == "__main__":
    main()
