"""The algorithms' help pages: the README's section of each, rendered to HTML by Qt's own
Markdown reader (QTextDocument, Qt 5.14 and later) into the Processing temporary folder."""
import hashlib
import os

from ..layers.resources import PLUGIN_DIR

README = os.path.join(PLUGIN_DIR, "README.md")


def readme_section(text, title):
    """The Markdown of the section whose heading starts with ``title`` (its heading and
    subsections, up to the next heading of its level or above); "" when there is none."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        level = len(line) - len(line.lstrip("#"))
        if 0 < level <= 4 and line[level:].strip().startswith(title):
            end = len(lines)
            for j in range(i + 1, len(lines)):
                lj = len(lines[j]) - len(lines[j].lstrip("#"))
                if 0 < lj <= level and lines[j][lj:lj + 1] == " ":
                    end = j
                    break
            return "\n".join(lines[i:end]) + "\n"
    return ""


def help_page(title, folder):
    """The path of an HTML page of README section ``title`` in ``folder`` (written when the README
    changed since), or "" when the README or the section is missing."""
    try:
        with open(README, encoding="utf-8") as fh:
            section = readme_section(fh.read(), title)
    except OSError:
        return ""
    if not section:
        return ""
    digest = hashlib.sha1(section.encode("utf-8")).hexdigest()[:12]
    path = os.path.join(folder, f"seqadjust-help-{digest}.html")
    if not os.path.exists(path):
        from qgis.PyQt.QtGui import QTextDocument
        doc = QTextDocument()
        doc.setMarkdown(section)
        title_key = getattr(QTextDocument, "DocumentTitle", None)
        if title_key is None:                      # PyQt6: scoped enums only
            title_key = QTextDocument.MetaInformation.DocumentTitle
        doc.setMetaInformation(title_key, f"SeqAdjust: {title}")
        with open(path + ".part", "w", encoding="utf-8") as fh:
            fh.write(doc.toHtml())
        os.replace(path + ".part", path)
    return path
