"""Print the book to one PDF with the system's Chromium: no LaTeX needed.

``make pdf`` builds the book as one HTML page (Sphinx's ``singlehtml`` builder: every chapter
in reading order after the table of contents, cross-references as links within the page) and
then runs this script, which serves that page from 127.0.0.1 (MathJax loads its fonts over
HTTP, not from ``file://``) and has headless Chromium print it. Chromium waits until MathJax
has typeset every formula (virtual time stands still while a fetch is pending), keeps the
links within the page as links within the PDF, and writes the headings as the PDF's outline
(the bookmarks a PDF reader shows beside the pages).

Usage: ``python scripts/book_pdf.py SINGLEHTML_DIR OUTPUT.pdf``
"""

import argparse
import functools
import http.server
import pathlib
import shutil
import subprocess
import sys
import tempfile
import threading

FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-sync",
    "--disable-background-networking", "--disable-component-update", "--no-proxy-server",
    # The book needs nothing from other hosts; a request that tried would hang the print.
    "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
    "--virtual-time-budget=120000", "--run-all-compositor-stages-before-draw",
    "--no-pdf-header-footer", "--generate-pdf-document-outline",
)


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):
        pass


def print_pdf(site, pdf, chromium=None):
    """Serve ``site`` and print its ``index.html`` to ``pdf``; returns the path of the PDF."""
    chromium = chromium or shutil.which("chromium")
    if chromium is None:
        raise SystemExit("book_pdf: Chromium is needed (Debian: apt-get install chromium)")
    site, pdf = pathlib.Path(site).resolve(), pathlib.Path(pdf).resolve()
    if not (site / "index.html").is_file():
        raise SystemExit(f"book_pdf: {site}/index.html not found: build the singlehtml book first")
    pdf.parent.mkdir(parents=True, exist_ok=True)
    handler = functools.partial(_QuietHandler, directory=str(site))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        with tempfile.TemporaryDirectory() as profile:
            url = f"http://127.0.0.1:{server.server_address[1]}/index.html"
            command = [chromium, *FLAGS, f"--user-data-dir={profile}", f"--print-to-pdf={pdf}", url]
            process = subprocess.run(command, capture_output=True, text=True, timeout=900)
    finally:
        server.shutdown()
        server.server_close()
    if process.returncode != 0 or not pdf.is_file():
        raise SystemExit(f"book_pdf: Chromium failed (exit {process.returncode}): {process.stderr[-2000:]}")
    return pdf


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("site", help="the folder of the singlehtml build (with index.html)")
    parser.add_argument("pdf", help="where to write the PDF")
    args = parser.parse_args(argv)
    pdf = print_pdf(args.site, args.pdf)
    print(f"The book as PDF: {pdf} ({pdf.stat().st_size / 1e6:.1f} MB)")


if __name__ == "__main__":
    sys.exit(main())
