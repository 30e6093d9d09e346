"""What the Processing dialogs show: help strings that QGIS lays out as written."""
from html.parser import HTMLParser

MAX_LABEL = 66      # characters: about 560 px in the test's font
ABBREVIATIONS = {"CRS", "GNSS", "IMU"}      # words, though parameters are named so too
BLOCK_TAGS = {"p", "ul", "ol", "li", "h2", "h3", "h4", "table", "tr", "td", "th", "pre", "div"}
VOID_TAGS = {"br", "hr", "img"}


class _Structure(HTMLParser):
    """Text outside any block element, tags closed that were not open, and tags left open."""

    def __init__(self):
        super().__init__()
        self.open, self.loose, self.errors = [], [], []

    def handle_starttag(self, tag, attrs):
        if tag in VOID_TAGS:
            return
        if tag == "p" and "p" in self.open:
            self.errors.append("a paragraph inside a paragraph")
        self.open.append(tag)

    def handle_endtag(self, tag):
        if tag not in self.open:
            self.errors.append(f"</{tag}> without <{tag}>")
            return
        while self.open.pop() != tag:
            pass

    def handle_data(self, data):
        if data.strip() and not BLOCK_TAGS.intersection(self.open):
            self.loose.append(data.strip()[:60])


def test_every_help_string_is_one_line_of_well_formed_html(qgis_app):
    """QGIS 3.22's dialog turns every line of shortHelpString into a paragraph of its own, which
    split sentences mid-phrase and took list items out of their lists: the help of every algorithm
    is one line, all its text inside paragraphs, lists or headings, every tag closed."""
    from qgis.core import QgsApplication
    algorithms = QgsApplication.processingRegistry().providerById("seqadjust").algorithms()
    assert len(algorithms) >= 9
    for alg in algorithms:
        text = alg.shortHelpString()
        assert text and "\n" not in text, alg.name()
        parsed = _Structure()
        parsed.feed(text)
        parsed.close()
        assert not parsed.loose and not parsed.errors and not parsed.open, \
            (alg.name(), parsed.loose[:3], parsed.errors[:3], parsed.open)


def test_labels_are_words_distinct_within_a_dialog_with_the_name_in_the_tooltip(qgis_app):
    """No two parameters of a dialog share a label (the advanced field parameters say their
    table: "Image measurements: point id field"), no label or option spells another parameter's
    name (MAX_REJECTIONS), no label is longer than MAX_LABEL, and every tooltip gives the
    parameter's name for scripts."""
    import re
    from qgis.core import QgsApplication
    for alg in QgsApplication.processingRegistry().providerById("seqadjust").algorithms():
        params = alg.parameterDefinitions()
        names = {p.name() for p in params}
        labels = [p.description() for p in params]
        assert len(labels) == len(set(labels)), (alg.name(), sorted(l for l in labels if labels.count(l) > 1))
        for p in params:
            texts = [p.description()] + list(getattr(p, "options", lambda: [])())
            spelled = {t for text in texts for t in re.findall(r"\b[A-Z][A-Z0-9_]{2,}\b", text)} & names - ABBREVIATIONS
            assert not spelled, (alg.name(), p.name(), spelled)
            assert p.name() in p.help(), (alg.name(), p.name(), p.help())
            # the dialog's default width holds the label (a 645 px one forced a scrollbar):
            # what a short label leaves out is in the tooltip
            assert len(p.description()) <= MAX_LABEL, (alg.name(), p.name(), p.description())
    fields = [p.description() for p in
              QgsApplication.processingRegistry().algorithmById("seqadjust:blockadjustment").parameterDefinitions()
              if p.name().startswith("MEASUREMENTS_FIELD_")]
    assert "Image measurements: point id field" in fields


def test_every_algorithm_has_a_help_page_of_its_readme_section(qgis_app):
    """The dialog's Help button opens helpUrl(): a local HTML page of the README's section on the
    algorithm (rendered by Qt's Markdown reader), with the heading and the algorithm's id."""
    import html
    import re
    from urllib.parse import urlparse, unquote
    from qgis.core import QgsApplication
    for alg in QgsApplication.processingRegistry().providerById("seqadjust").algorithms():
        url = alg.helpUrl()
        assert url.startswith("file://"), alg.name()
        path = unquote(urlparse(url).path)
        with open(path, encoding="utf-8") as fh:
            text = html.unescape(re.sub(r"<[^>]+>", " ", fh.read()))
        words = " ".join(text.split())
        assert alg.HELP_SECTION in words, alg.name()
        assert f"seqadjust:{alg.name()}" in words or alg.name() in words, alg.name()
