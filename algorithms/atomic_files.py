"""Moving finished outputs into place so that a reader sees the old file or the new one, never
a part: renames within one folder, and layers copied into an existing GeoPackage under a
temporary name and renamed inside one SQLite transaction."""
import os

from qgis.core import QgsProcessingException


def move_with_sidecars(temp, path):
    """os.replace ``temp`` onto ``path``, and the files that share its name stem (a shapefile's
    .dbf, .shx, .prj, .cpg) onto ``path``'s stem."""
    folder = os.path.dirname(temp)
    t_stem, t_ext = os.path.splitext(os.path.basename(temp))
    p_stem = os.path.splitext(path)[0]
    for name in os.listdir(folder):
        stem, ext = os.path.splitext(name)
        if stem == t_stem and ext != t_ext:
            os.replace(os.path.join(folder, name), p_stem + ext)
    os.replace(temp, path)


def merge_geopackage_layers(temp, path, layers):
    """Copy ``layers`` of GeoPackage ``temp`` into the existing GeoPackage ``path``: each is
    copied under a temporary name first, then the old layers are dropped and the new ones renamed
    in one transaction, so that ``path`` has either all old or all new layers."""
    from osgeo import gdal
    gdal.UseExceptions()
    try:
        src = gdal.OpenEx(temp, gdal.OF_VECTOR)
        dst = gdal.OpenEx(path, gdal.OF_VECTOR | gdal.OF_UPDATE)
    except RuntimeError as exc:
        raise QgsProcessingException(f"Could not open {path} to add layers: {exc}") from None
    suffix = f"__seqadjust_{os.getpid()}"
    staged = []
    try:
        for name in layers:
            dst.CopyLayer(src.GetLayerByName(name), name + suffix)
            staged.append(name)
        dst.StartTransaction()
        for name in layers:
            for i in range(dst.GetLayerCount()):
                if dst.GetLayer(i).GetName().lower() == name.lower():
                    dst.DeleteLayer(i)
                    break
            dst.GetLayerByName(name + suffix).Rename(name)
        dst.CommitTransaction()
    except RuntimeError as exc:
        try:
            dst.RollbackTransaction()
        except RuntimeError:
            pass
        for name in staged:
            for i in range(dst.GetLayerCount()):
                if dst.GetLayer(i).GetName() == name + suffix:
                    dst.DeleteLayer(i)
                    break
        raise QgsProcessingException(f"Could not write layers {', '.join(layers)} into {path}: {exc}; "
                                     "the file is unchanged") from None
    finally:
        src = dst = None
    os.remove(temp)
