"""``positional_replace``: a faster ``_replace`` for the control laws' NamedTuple states.

``NamedTuple._replace`` builds its result through a keyword dict and ``map`` (about 1 µs per call);
the ASMC replaces up to ten states per step, some 8 % of an in-process step. The method generated
here takes the same keyword-only arguments and builds the tuple positionally, as ``namedtuple``
itself generates its ``__new__``: same fields, same values, so every flight is bit-identical
(``tests/firmware_py/test_fast_replace.py``). Unknown fields raise ``TypeError`` as before.
"""

from __future__ import annotations

_KEEP = object()  # "this field is not replaced"


def positional_replace(cls):
    """Class decorator: give the NamedTuple ``cls`` a positional ``_replace``."""
    fields = cls._fields
    args = ", ".join(f"{n}=_KEEP" for n in fields)
    body = ", ".join(f"self[{i}] if {n} is _KEEP else {n}" for i, n in enumerate(fields))
    ns = {"_KEEP": _KEEP, "_new": tuple.__new__, "_cls": cls}
    exec(f"def _replace(self, *, {args}):\n    return _new(_cls, ({body},))\n", ns)  # noqa: S102
    ns["_replace"].__doc__ = f"A copy of the {cls.__name__} with the given fields replaced."
    cls._replace = ns["_replace"]
    return cls
