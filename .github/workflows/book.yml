# Publish the book on GitHub Pages: on every push to main, run the test suite, build the book
# with every chapter executed, print it to a PDF, and deploy the static site in _build/html
# with the PDF in it (pgcourse.pdf beside index.html).
# (Settings > Pages > Source: "GitHub Actions" must be chosen once for the repository.)
name: book

on:
  push:
    branches: [main]
  workflow_dispatch:

# Read the repository; write to Pages, with an OIDC token proving where the upload came from.
permissions:
  contents: read
  pages: write
  id-token: write

# One deployment at a time; a newer push waits rather than cancelling one that is under way.
concurrency:
  group: pages
  cancel-in-progress: false

jobs:
  build:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: Headless Chromium for the page-rendering tests
        # The runner image ships Google Chrome; tests/test_book.py looks for `chromium`.
        run: |
          if ! command -v chromium >/dev/null; then
            sudo ln -s "$(command -v google-chrome)" /usr/local/bin/chromium
          fi
      - name: The accessibility checker the book tests run (axe-core, package.json)
        run: npm ci --no-audit --no-fund
      - name: Test
        run: make test
      - name: Build the book
        run: make book
      - name: The book as one PDF, published beside the pages
        run: |
          make pdf
          cp _build/pdf/pgcourse.pdf _build/html/pgcourse.pdf
      - uses: actions/upload-pages-artifact@v3
        with:
          path: _build/html

  deploy:
    needs: build
    runs-on: ubuntu-latest
    environment:
      name: github-pages
      url: ${{ steps.deployment.outputs.page_url }}
    steps:
      - id: deployment
        uses: actions/deploy-pages@v4
