"""Make the README's screenshots: the `mocapkit view` player and a `mocapkit report` page of
a real capture (the tennis serve with real-style gaps, filled by `auto`).

    python docs/make_screenshots.py [--data ../shared/data] [--out docs]

Needs headless Chromium (Debian's `chromium`). Writes view.png and report.png.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CAPTURE = "kineticstoolkit/data/kinematics_tennis_serve_nan.c3d"  # Apache-2.0
FRAME = 680  # inside the longest filled gap (RSHO)


def shoot(page: Path, png: Path, size: tuple[int, int], fragment: str = "") -> None:
    exe = next(p for p in map(shutil.which, ("chromium", "chromium-browser")) if p)
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run([exe, "--headless", "--no-sandbox", "--use-angle=swiftshader",
                        "--enable-unsafe-swiftshader", "--hide-scrollbars",
                        "--host-resolver-rules=MAP * ~NOTFOUND", f"--user-data-dir={profile}",
                        f"--window-size={size[0]},{size[1]}", f"--screenshot={png}",
                        page.resolve().as_uri() + fragment],
                       check=True, capture_output=True, timeout=120)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data")
    ap.add_argument("--out", type=Path, default=ROOT / "docs")
    args = ap.parse_args()

    import mocapkit.io
    from mocapkit.fill import fill
    from mocapkit.view import trial_links, write_view
    from mocapkit.view._quality import quality_report
    from mocapkit.view._report import page, report_body

    trial = mocapkit.io.read(args.data / CAPTURE)
    filled, fill_report = fill(trial, method="auto")
    with tempfile.TemporaryDirectory() as tmp:
        view = Path(tmp) / "view.html"
        write_view(filled, view)
        shoot(view, args.out / "view.png", (1200, 1000),
              f"#frame={FRAME}&view=-1.2,0.3&size=1200x470")
        report = quality_report(filled, trial_links(filled), fill_report=fill_report)
        rep = Path(tmp) / "report.html"
        rep.write_text(page(report_body(report, Path(CAPTURE).name), "report"))
        shoot(rep, args.out / "report.png", (1100, 1500))
    print(f"wrote {args.out / 'view.png'} and {args.out / 'report.png'}")


if __name__ == "__main__":
    main()
