"""PDF fonts embedded without their OpenType layout tables: the same pages, written faster.

matplotlib embeds a subset of every TrueType font a PDF uses (``pdf.fonttype`` 42), made
by fontTools. Most of that subsetting's time is spent reading and closing over the
font's layout tables (GSUB, GPOS, GDEF; and MATH): DejaVu Sans's take about 0.05 of the
0.07 s each PDF spends on it, a sixth of a report's figure writing. A PDF never uses
them: matplotlib has already shaped the text (placed every glyph, kerning included)
when it writes the page, and a PDF viewer draws the glyphs where the page puts them.
``lean_subsetting()`` drops the tables from the subset. The page content is the same
bytes and the embedded glyphs the same outlines (tests/test_saving.py); only the
embedded font program is smaller.

It replaces matplotlib's ``_backend_pdf_ps.get_glyphs_subset`` (a private function)
while a PDF is written, with a copy that adds the tables to fontTools' ``drop_tables``.
Where a matplotlib version lacks the function or the result type it builds on,
``lean_subsetting()`` changes nothing and matplotlib subsets as usual.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

# Tables a PDF's embedded TrueType font does not use: text shaping (the page already
# holds the positioned glyphs) and math layout.
LAYOUT_TABLES = ("GSUB", "GPOS", "GDEF", "MATH")


def _lean_glyphs_subset(fontfile, glyphs):
    """matplotlib's ``get_glyphs_subset`` (3.11) with the layout tables dropped."""
    from fontTools import subset
    from matplotlib.backends import _backend_pdf_ps as pdf_ps

    options = subset.Options(glyph_names=True, recommended_glyphs=True)
    # matplotlib's own list of tables a subset drops, then the layout tables
    options.drop_tables += ["FFTM", "PfEd", "BDF", "meta", "MERG", "TSIV", "Zapf", "bdat",
                            "bloc", "cidg", "fdsc", "feat", "fmtx", "fond", "just", "kerx",
                            "ltag", "morx", "trak", "xref", *LAYOUT_TABLES]
    options.font_number = fontfile.face_index
    font = subset.load_font(fontfile, options)
    subsetter = subset.Subsetter(options=options)
    subsetter.populate(gids=glyphs)
    subsetter.subset(font)
    return pdf_ps.SubsetResults(font, subsetter.glyph_index_map)._as_cm()


def available() -> bool:
    """Whether this matplotlib has what ``lean_subsetting`` replaces and builds on."""
    try:
        from matplotlib.backends import _backend_pdf_ps as pdf_ps
    except ImportError:
        return False
    results = getattr(pdf_ps, "SubsetResults", None)
    return (callable(getattr(pdf_ps, "get_glyphs_subset", None)) and results is not None
            and hasattr(results, "_as_cm"))


@contextlib.contextmanager
def lean_subsetting(enabled: bool = True) -> Iterator[None]:
    """Inside, PDFs embed their fonts without ``LAYOUT_TABLES`` (module docstring)."""
    if not enabled or not available():
        yield
        return
    from matplotlib.backends import _backend_pdf_ps as pdf_ps

    own = pdf_ps.get_glyphs_subset
    pdf_ps.get_glyphs_subset = _lean_glyphs_subset
    try:
        yield
    finally:
        pdf_ps.get_glyphs_subset = own
