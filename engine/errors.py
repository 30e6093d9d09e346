"""Typed errors of the engine. The QGIS layer turns them into QgsProcessingException."""


class AdjustmentError(Exception):
    """Base class of every error the engine raises on purpose."""


class InputError(AdjustmentError):
    """Bad input data, located by table, row (or id) and field."""

    def __init__(self, table, message, row=None, field=None):
        self.table = table
        self.row = row
        self.field = field
        where = table
        if row is not None:
            where += f", row {row}"
        if field is not None:
            where += f", field '{field}'"
        super().__init__(f"{where}: {message}")


class DatumDefectError(AdjustmentError):
    """The control does not fix the seven-parameter datum of the block."""


class SingularSystemError(AdjustmentError):
    """The normal equations are singular for a reason other than the datum."""


class DivergenceError(AdjustmentError):
    """Gauss-Newton did not converge within the allowed iterations."""


class UndeterminedError(AdjustmentError):
    """A sequential removal would leave photos or points undetermined."""


class CancelledError(AdjustmentError):
    """The user cancelled the adjustment."""
