"""Which extra of ``pip install rlverify[...]`` each command needs, and the one-line error that says
so when a module of that extra is missing.

``pip install rlverify`` alone is the torch-free tier (the NumPy reference, the registry and the
kit's NumPy backend); the extras add the rest (see ``[project.optional-dependencies]``).
"""

from __future__ import annotations

from rlverify.errors import RlverifyError

__all__ = ["OPTIONAL_MODULES", "MissingDependency", "missing_dependency"]

OPTIONAL_MODULES = frozenset({"torch", "gymnasium", "matplotlib", "tqdm", "scipy", "ray"})
"""The top-level modules that only an extra installs."""

_COMMAND_EXTRAS: dict[str, tuple[str, str]] = {
    "verify": ("torch", ""),
    "check": ("torch", " (or check with --backend numpy)"),
    "evaluate": ("agents", ""),
    "presets": ("agents", ""),
    "train": ("train", ""),
    "sweep": ("sweep", ""),
    "report": ("sweep", ""),
}


class MissingDependency(RlverifyError, ModuleNotFoundError):
    """A command needs a module that only one of rlverify's extras installs."""


def missing_dependency(error: ModuleNotFoundError, command: str) -> MissingDependency | None:
    """The error to report for ``error`` raised while running ``command``, naming the extra that
    installs the missing module; ``None`` when the module is not one of the extras'."""
    module = (error.name or "").partition(".")[0]
    if module not in OPTIONAL_MODULES:
        return None
    extra, hint = _COMMAND_EXTRAS.get(command, ("train", ""))
    return MissingDependency(
        f"{module} is not installed: pip install 'rlverify[{extra}]'{hint}", name=module
    )
