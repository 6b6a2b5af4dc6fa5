"""report.html is valid, self-contained HTML made by the markdown library: a title, real lists, tables, figures."""

from html.parser import HTMLParser
from pathlib import Path

import cv2
import numpy as np

from costmap_data.evaluate.report import write_report


class _Tags(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.stack: list[str] = []
        self.seen: list[tuple[str, str | None]] = []  # (tag, parent)
        self.title = ""
        self.srcs: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.seen.append((tag, self.stack[-1] if self.stack else None))
        if tag == "img":
            self.srcs.append(dict(attrs).get("src") or "")
        elif tag not in ("meta", "br", "hr"):
            self.stack.append(tag)

    def handle_endtag(self, tag: str) -> None:
        assert self.stack and self.stack[-1] == tag, f"</{tag}> closes {self.stack[-1:]}"
        self.stack.pop()

    def handle_data(self, data: str) -> None:
        if self.stack and self.stack[-1] == "title":
            self.title += data


def test_report_html_is_self_contained_with_title_lists_and_figures(tmp_path: Path) -> None:
    fig = tmp_path / "frames.png"
    cv2.imwrite(str(fig), np.zeros((4, 4, 3), np.uint8))
    scores = {"target": "topdown", "preset": "tiny", "split": "test", "frames": 3, "score": 0.9,
              "run_dir": "RUN", "data_dir": "DATA", "per_run": {"run-0": 0.9},
              "topdown_frame": {"score_all_track": 0.8, "coverage_of_track": 0.5}}
    _, html_path = write_report(tmp_path, scores, [fig])
    text = html_path.read_text(encoding="utf-8")
    parser = _Tags()
    parser.feed(text)
    assert parser.stack == []  # every element closed
    assert parser.title == "Evaluation of RUN"  # no Markdown backticks in the title
    assert all(parent in ("ul", "ol") for tag, parent in parser.seen if tag == "li")
    assert ("table", "body") in parser.seen
    assert parser.srcs and all(s.startswith("data:image/png;base64,") for s in parser.srcs)
    assert "`" not in text
