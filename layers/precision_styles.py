"""Renderers that show precision: points by kind where single points can be read and by their
horizontal standard deviation zoomed out beyond that, photos by the standard deviation of
their position. Applied after the layers' QML styles (their symbols are kept)."""
import numpy as np

COLOURS = ((26, 150, 65), (166, 217, 106), (255, 255, 191), (253, 174, 97), (215, 25, 28))
FAR_SIZE_MM = 1.0     # the points' marker size zoomed out, where they stand for the block
HORIZONTAL = {"points": 'sqrt("sx" * "sx" + "sy" * "sy")', "photos": 'sqrt("sX" * "sX" + "sY" * "sY")'}


def class_breaks(values, classes=len(COLOURS)):
    """Upper bounds of up to ``classes`` classes of equal counts of the finite ``values``
    (quantiles; classes that would be empty are merged), the last the maximum."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if not len(v):
        return []
    return sorted(set(float(q) for q in np.quantile(v, np.linspace(0, 1, classes + 1)[1:])))


def _ranges(base_symbol, breaks, lower):
    from qgis.core import QgsRendererRange
    from qgis.PyQt.QtGui import QColor
    ranges, lo = [], lower
    for k, hi in enumerate(breaks):
        symbol = base_symbol.clone()
        symbol.setColor(QColor(*COLOURS[min(len(COLOURS) - 1, round(k * (len(COLOURS) - 1) / max(len(breaks) - 1, 1)))]))
        ranges.append(QgsRendererRange(lo, hi, symbol, f"horizontal sd {lo:.3g} - {hi:.3g} m"))
        lo = hi
    return ranges


def photos_renderer(breaks, lower):
    """renderer(layer) for the photos: graduated by sqrt(sX^2 + sY^2) in the classes ``breaks``
    (from ``lower``), their symbol the style's."""
    def make(layer):
        from qgis.core import QgsGraduatedSymbolRenderer
        style = layer.renderer()
        base = style.symbol().clone() if hasattr(style, "symbol") and style.symbol() is not None else None
        if base is None or not breaks:
            return style.clone()
        return QgsGraduatedSymbolRenderer(HORIZONTAL["photos"], _ranges(base, breaks, lower))
    return make


def points_renderer(breaks, lower, visible_to):
    """renderer(layer) for the points: the style's categories by kind down to the scale
    ``visible_to`` (a denominator, where the ellipses stop), beyond it (zoomed out) graduated by
    the horizontal standard deviation in the classes ``breaks`` (from ``lower``)."""
    def make(layer):
        from qgis.core import QgsRuleBasedRenderer
        style = layer.renderer()
        if not breaks or not visible_to > 0 or not hasattr(style, "categories"):
            return style.clone()
        by_kind = QgsRuleBasedRenderer.convertFromRenderer(style)
        root = QgsRuleBasedRenderer.Rule(None)
        near = QgsRuleBasedRenderer.Rule(None, 0, int(visible_to), "", "by kind")
        for child in by_kind.rootRule().children():
            near.appendChild(child.clone())
        far = QgsRuleBasedRenderer.Rule(None, int(visible_to), 0, "", "by horizontal standard deviation")
        categories = style.categories()       # copies: their symbols live as long as the list
        base = (categories[0].symbol() if categories else style.sourceSymbol()).clone()
        lo = lower
        for rng in _ranges(base, breaks, lower):
            expr = f'{HORIZONTAL["points"]} > {lo!r} AND {HORIZONTAL["points"]} <= {rng.upperValue()!r}' if lo != lower \
                else f'{HORIZONTAL["points"]} <= {rng.upperValue()!r}'
            symbol = rng.symbol().clone()
            if hasattr(symbol, "setSize"):       # small dots: thousands of points make the map
                symbol.setSize(min(symbol.size(), FAR_SIZE_MM))
            far.appendChild(QgsRuleBasedRenderer.Rule(symbol, 0, 0, expr, rng.label()))
            lo = rng.upperValue()
        root.appendChild(near)
        root.appendChild(far)
        return QgsRuleBasedRenderer(root)
    return make
