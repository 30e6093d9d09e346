"""The precision map as a GeoTIFF (GDAL) and its colour ramp in QGIS."""


def write_geotiff(path, grid, crs_wkt):
    """``grid`` as a two-band float32 GeoTIFF (NaN no data), in the CRS of ``crs_wkt``."""
    from osgeo import gdal
    rows, cols = grid.shape
    driver = gdal.GetDriverByName("GTiff")
    ds = driver.Create(path, cols, rows, 2, gdal.GDT_Float32, options=["COMPRESS=DEFLATE", "TILED=YES"])
    if ds is None:
        raise OSError(f"{path}: GDAL could not create the precision map")
    try:
        ds.SetGeoTransform((grid.origin[0], grid.cell, 0.0, grid.origin[1], 0.0, -grid.cell))
        if crs_wkt:
            ds.SetProjection(crs_wkt)
        for b, name in enumerate(("horizontal standard deviation (m)", "vertical standard deviation (m)")):
            band = ds.GetRasterBand(b + 1)
            band.SetNoDataValue(float("nan"))
            band.SetDescription(name)
            band.WriteArray(grid.bands[b])
        ds.FlushCache()
    finally:
        ds = None


def precision_renderer(layer):
    """A pseudocolour rendering of the precision map's band 1 (horizontal standard deviation),
    green to red from its minimum to its maximum in five classes."""
    from qgis.core import (QgsColorRampShader, QgsGradientColorRamp, QgsRasterBandStats, QgsRasterShader,
                           QgsSingleBandPseudoColorRenderer)
    from qgis.PyQt.QtGui import QColor
    provider = layer.dataProvider()
    stats = provider.bandStatistics(1, QgsRasterBandStats.Min | QgsRasterBandStats.Max)
    lo, hi = stats.minimumValue, stats.maximumValue
    if not hi > lo:
        hi = lo + 1e-6
    ramp = QgsGradientColorRamp(QColor(26, 150, 65), QColor(215, 25, 28))
    shader = QgsColorRampShader(lo, hi, ramp)
    shader.classifyColorRamp(5, -1)
    raster_shader = QgsRasterShader()
    raster_shader.setRasterShaderFunction(shader)
    renderer = QgsSingleBandPseudoColorRenderer(provider, 1, raster_shader)
    renderer.setClassificationMin(lo)
    renderer.setClassificationMax(hi)
    return renderer
