"""SeqAdjust QGIS plugin: the repository root is the plugin folder (package ``seqadjust``)."""


def _import_numpy_with_its_own_blas():
    """Import numpy so that its matrix products run on the BLAS it was built against.

    QGIS's executables load GSL's reference CBLAS (libgslcblas, a dependency of
    libqgis_analysis) into the global symbol scope; numpy imported after that binds cblas_dgemm
    and its kin there instead of to OpenBLAS (seen with LD_DEBUG=bindings in qgis_process
    3.22): single-threaded textbook loops, which made the adjustment's covariance step twice
    as slow inside qgis_process as outside. Imported with RTLD_DEEPBIND, numpy's extension
    modules resolve their symbols in their own dependencies (libcblas.so.3: OpenBLAS) first.
    Nothing changes when numpy is already imported (by QGIS or another plugin) or where the
    flag does not exist (not glibc)."""
    import os
    import sys
    if "numpy" in sys.modules or not hasattr(os, "RTLD_DEEPBIND"):
        return
    flags = sys.getdlopenflags()
    try:
        sys.setdlopenflags(flags | os.RTLD_DEEPBIND)
        import numpy  # noqa: F401
    finally:
        sys.setdlopenflags(flags)


_import_numpy_with_its_own_blas()


def classFactory(iface):  # noqa: N802 (QGIS API name)
    from .plugin.plugin import SeqAdjustPlugin
    return SeqAdjustPlugin(iface)
