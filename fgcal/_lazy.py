"""Names a package imports on first use: the one body of ``fgcal``'s and ``fgcal.experiments``' PEP 562
``__getattr__`` over their ``_LAZY`` tables (name -> (module, attribute)).

It sits with ``errors`` at the bottom of the layer order and imports nothing but ``importlib``; the two
``__getattr__`` import it on their first call, so ``import fgcal`` imports no more than before (no numpy: the CLI
starts the workers' fork server first, docs/speed.md section 15).
"""

from __future__ import annotations

from importlib import import_module


def lazy_attribute(namespace: dict[str, object], package: str, name: str, *tables: dict[str, tuple[str, str]]
                   ) -> object:
    """The value of ``name`` from the first of ``tables`` that has it, (module, attribute) imported now (attribute
    ``""``: the module itself), and stored in ``namespace`` (the package's globals: the next lookup is a plain
    attribute); a name no table has is the AttributeError ``module '<package>' has no attribute '<name>'``."""
    for table in tables:
        if name in table:
            module, attr = table[name]
            value = import_module(module)
            value = getattr(value, attr) if attr else value
            namespace[name] = value
            return value
    raise AttributeError(f"module {package!r} has no attribute {name!r}")
