"""Reading ``report.html`` back (objm report --html) with the standard library's HTML parser,
and finding a system Chromium to render it in."""

from __future__ import annotations

import re
import shutil
from dataclasses import dataclass, field
from html.parser import HTMLParser
from pathlib import Path

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")
#: What would reach the network anywhere in the text: a web URL, a CSS url() or @import.
EXTERNAL = re.compile(r"https?://|\burl\(|@import", re.I)


def find_chromium() -> str | None:
    """The first Chromium or Chrome on PATH (or in /usr/bin, /snap/bin), else None."""
    for name in CHROMIUM_NAMES:
        found = shutil.which(name) or shutil.which(name, path="/usr/bin:/snap/bin:/usr/local/bin")
        if found:
            return found
    return None


@dataclass
class Page:
    """What a test reads from the page: the table's cells, pictures, links, gallery items."""

    cells: list[dict] = field(default_factory=list)       # <td> of the report table: attributes + "text"
    headers: list[str] = field(default_factory=list)      # its <thead> cells' text
    row_names: list[str] = field(default_factory=list)    # its rows' <th scope=row> text
    images: list[str] = field(default_factory=list)       # every <img src>
    videos: list[str] = field(default_factory=list)       # every <video src>
    links: list[str] = field(default_factory=list)        # every href
    items: list[dict] = field(default_factory=list)       # <article class="item …"> attributes (+ "hidden")
    sections: list[dict] = field(default_factory=list)    # <section class="run"> attributes (id, data-dirs …)
    body: dict = field(default_factory=dict)              # <body> attributes
    by_id: dict[str, str] = field(default_factory=dict)   # text of elements with an id
    meta: list[dict] = field(default_factory=list)        # <meta> attributes
    text: str = ""                                        # the whole page as given


class _Reader(HTMLParser):
    def __init__(self, page: Page) -> None:
        super().__init__(convert_charrefs=True)
        self.page, self.in_table, self.section = page, False, None
        self.cell: dict | None = None
        self.open_ids: list[tuple[str, str, list[str]]] = []  # (tag, id, text parts)

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: (v if v is not None else "") for k, v in attrs}
        if tag == "table" and a.get("id") == "report-table":
            self.in_table = True
        elif self.in_table and tag in ("thead", "tbody"):
            self.section = tag
        elif self.in_table and tag in ("td", "th"):
            self.cell = {**a, "tag": tag, "text": "", "part": self.section}
        if tag == "img":
            self.page.images.append(a.get("src", ""))
        elif tag == "video":
            self.page.videos.append(a.get("src", ""))
        elif tag == "article" and "item" in a.get("class", "").split():
            self.page.items.append(a)
        elif tag == "section" and "run" in a.get("class", "").split():
            self.page.sections.append(a)
        elif tag == "body":
            self.page.body = a
        elif tag == "meta":
            self.page.meta.append(a)
        if "href" in a:
            self.page.links.append(a["href"])
        if "id" in a and tag not in ("img", "input", "meta"):
            self.open_ids.append((tag, a["id"], []))

    def handle_endtag(self, tag: str) -> None:
        if tag == "table" and self.in_table:
            self.in_table = False
        elif self.cell is not None and tag == self.cell["tag"]:
            cell, self.cell = self.cell, None
            if cell["part"] == "thead":
                self.page.headers.append(cell["text"])
            elif cell["tag"] == "th":
                self.page.row_names.append(cell["text"])
            else:
                self.page.cells.append(cell)
        if self.open_ids and self.open_ids[-1][0] == tag:
            _, ident, parts = self.open_ids.pop()
            self.page.by_id[ident] = "".join(parts)

    def handle_data(self, data: str) -> None:
        if self.cell is not None:
            self.cell["text"] += data
        for _, _, parts in self.open_ids:
            parts.append(data)


def run_items(page: Page, run_dir: Path) -> dict[tuple[str, str], dict]:
    """The gallery items of the run in ``run_dir``, by (kind, id)."""
    anchor = next(s["id"] for s in page.sections if str(run_dir) in s["data-dirs"].split(";"))
    return {(i["data-kind"], i["data-id"]): i for i in page.items if i["data-run"] == anchor}


def parse_page(html: str) -> Page:
    """Parse ``report.html`` (as written, or as a browser's ``--dump-dom`` gives it back)."""
    page = Page(text=html)
    _Reader(page).feed(html)
    return page


def markdown_cells(markdown: str) -> dict[tuple[str, str], str]:
    """``report.md``'s table: (row, column label) → the cell's text."""
    lines = [line for line in markdown.splitlines() if line.startswith("| ") and not line.startswith("|---")]
    split = lambda line: [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]  # noqa: E731
    header = split(lines[0])[1:]
    out = {}
    for line in lines[1:]:
        row, *values = split(line)
        out.update({(row, col): value for col, value in zip(header, values)})
    return out


def assert_table_is_the_report(page: Page, report_dir: Path) -> None:
    """The page's table holds exactly ``report.json``'s cells (values, paper figures, flags) and shows
    ``report.md``'s text in each."""
    import json

    data = json.loads((report_dir / "report.json").read_text())
    md = markdown_cells((report_dir / "report.md").read_text())
    assert page.headers[1:] == [c["label"] for c in data["columns"]]
    assert page.row_names == data["rows"]
    assert len(page.cells) == len(data["cells"]) == len(data["rows"]) * len(data["columns"])
    by = {(c["data-row"], c["data-column"]): c for c in page.cells}
    for rec in data["cells"]:
        td = by[(rec["row"], rec["column"])]
        assert json.loads(td["data-value"]) == rec["value"], rec  # the very float report.json holds
        assert json.loads(td["data-paper"]) == rec["paper_percent"], rec
        assert td["data-flags"] == ";".join(rec["flags"])
        assert td["data-missing"] == ("true" if rec["missing"] else "false")
        assert td["text"] == md[(rec["row"], rec["column"])], rec  # what report.md shows, marks and all


def external_references(page: Page) -> list[str]:
    """Every ``src``/``href`` that is not a ``data:`` URI, an in-page anchor or a relative path; and any
    network URL anywhere in the text."""
    bad = [s for s in (*page.images, *page.videos, *page.links)
           if not (s.startswith(("data:", "#")) or not re.match(r"^[a-z][a-z0-9+.-]*:|^//", s, re.I))]
    stripped = re.sub(r"data:[a-z/+.-]+;base64,[A-Za-z0-9+/=]+", "", page.text)
    return bad + EXTERNAL.findall(stripped)
