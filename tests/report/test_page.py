"""The report page renders in headless Chromium: tables, figures, nothing blank."""

from __future__ import annotations

from pathlib import Path

import polars as pl

from stylepredict.report.page import render_page, table_html

from .chromium import screenshot


def _png(path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3))
    ax.plot([0, 1, 2], [0, 1, 0], lw=6, color="#d62728")
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def test_table_html_escapes_and_marks_paper_columns() -> None:
    html = table_html(pl.DataFrame({"model": ["<lr>"], "wa": [0.5], "paper_wa": [69.9]}))
    assert "&lt;lr&gt;" in html and "<lr>" not in html
    assert '<th class="paper">paper_wa</th>' in html
    assert "69.9" in html


def test_page_renders_in_chromium(tmp_path: Path) -> None:
    import matplotlib.image as mpimg

    (tmp_path / "figures").mkdir()
    figs = {"fig5": _png(tmp_path / "figures" / "fig5.png")}
    tables = {
        "table_ii": pl.DataFrame(
            {
                "axis": ["density"] * 2,
                "value": [5.0, 13.0],
                "tde_s": [0.3, 0.4],
                "paper_tde_s": [0.08, 0.15],
            }
        ),
        "table_v": None,
    }
    notes = {"table_ii": "two settings", "table_v": "not run: test"}
    page = render_page(tables, notes, figs, tmp_path / "report.html", meta={"seed": 0})
    text = page.read_text()
    assert 'src="figures/fig5.png"' in text and "not run: test" in text
    shot = screenshot(page, tmp_path / "shot.png", tmp_path / "profile", size="1000,1200")
    img = mpimg.imread(shot)[..., :3]
    assert img.shape[0] > 100 and img.shape[1] > 100
    # non-blank: a real spread of pixel values, dark text and the figure's red line present
    assert float(img.std()) > 0.05
    assert (img.mean(axis=2) < 0.3).mean() > 0.001
    red = (img[..., 0] > 0.7) & (img[..., 1] < 0.35) & (img[..., 2] < 0.35)
    assert red.sum() > 50, "the figure did not render"
