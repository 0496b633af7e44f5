"""Parameters: declared once (``table``), stored and persisted (``store``), served over MAVLink
(``protocol``), documented (``doc``: ``python -m firmware_py.params --doc``)."""

from firmware_py.params.protocol import ParamProtocol
from firmware_py.params.store import (
    ParamDef,
    ParamFileError,
    ParamStore,
    ParamTable,
    ParamTableError,
    f32,
    normalize_param_id,
)

__all__ = ["ParamDef", "ParamFileError", "ParamProtocol", "ParamStore", "ParamTable", "ParamTableError",
           "f32", "normalize_param_id"]
