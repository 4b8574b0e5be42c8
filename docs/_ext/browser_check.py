"""Open built pages in headless Chromium and check that every image has loaded.

    python docs/_ext/browser_check.py docs/_build/html index.html envs/uavugv.html \\
        tutorials/01_quickstart.html

A checker page, copied into the build folder for the run, loads each page in an iframe and
reports every ``<img>``'s ``complete`` flag and ``naturalWidth`` × ``naturalHeight`` (0 when
the browser could not load or decode it); Chromium's ``--dump-dom`` returns the report.
Exit status 1 when a page shows no image or any image did not load. Needs ``chromium``
(Debian: ``apt-get install -y chromium``).
"""

from __future__ import annotations

import argparse
import html
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

CHECKER = """<html><body><pre id="out">pending</pre><script>
const pages = (new URLSearchParams(location.search)).get("pages").split(",");
const out = document.getElementById("out");
const lines = [];
let left = pages.length;
for (const p of pages) {
  const f = document.createElement("iframe");
  f.style.width = "1280px"; f.style.height = "100000px";
  f.onload = () => setTimeout(() => {
    let n = 0;
    try {
      for (const i of f.contentDocument.images) {
        lines.push([p, i.getAttribute("src"), i.complete, i.naturalWidth, i.naturalHeight].join("\\t"));
        n++;
      }
    } catch (e) { n = 0; }  // a missing page: no document to read
    lines.push([p, "-", "page", n, 0].join("\\t"));
    if (--left === 0) out.textContent = lines.join("\\n");
  }, 2000);
  f.src = p;
  document.body.appendChild(f);
}
</script></body></html>
"""


def check(
    site: Path, pages: list[str], chromium: str = "chromium"
) -> list[tuple[str, str, bool, int, int]]:
    """(page, src, complete, width, height) for every image of ``pages``; (page, "-", ...) rows count."""
    exe = shutil.which(chromium)
    if exe is None:
        raise FileNotFoundError(f"{chromium} not found (Debian: apt-get install -y chromium)")
    checker = site / "_browser_check.html"
    checker.write_text(CHECKER)
    try:
        with tempfile.TemporaryDirectory() as profile:
            cmd = [
                exe,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--no-first-run",
                f"--user-data-dir={profile}",
                "--allow-file-access-from-files",
                "--virtual-time-budget=30000",
                "--dump-dom",
                f"{checker.resolve().as_uri()}?pages={','.join(pages)}",
            ]
            dom = subprocess.run(cmd, capture_output=True, text=True, timeout=300).stdout
    finally:
        checker.unlink()
    match = re.search(r'<pre id="out">(.*?)</pre>', dom, re.S)
    if match is None or match.group(1) == "pending":
        raise RuntimeError("the checker page did not finish (no report in the DOM)")
    rows = []
    for line in html.unescape(match.group(1)).splitlines():
        page, src, complete, w, h = line.split("\t")
        rows.append((page, src, complete in ("true", "page"), int(w), int(h)))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("site", type=Path, help="the built HTML folder")
    parser.add_argument("pages", nargs="+", help="pages relative to the site")
    args = parser.parse_args(argv)
    bad = 0
    rows = check(args.site, args.pages)
    for name in args.pages:
        mine = [r for r in rows if r[0] == name]
        count = sum(r[3] for r in mine if r[1] == "-")
        print(f"{name}: {count} images")
        bad += count == 0
        for _, src, complete, w, h in (r for r in mine if r[1] != "-"):
            ok = complete and w > 0 and h > 0
            bad += not ok
            print(f"  {'ok ' if ok else 'BAD'} {w}x{h}  {src}")
    print("all images loaded" if not bad else f"{bad} problem(s)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
