"""SeqAdjust QGIS plugin: the repository root is the plugin folder (package ``seqadjust``)."""


def classFactory(iface):  # noqa: N802 (QGIS API name)
    from .plugin.plugin import SeqAdjustPlugin
    return SeqAdjustPlugin(iface)
