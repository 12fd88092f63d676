"""Build the API reference (HTML) from the docstrings with pdoc, and fail on any warning.

    python docs/build_api.py [--out build/api]        (``make docs``; needs the ``docs`` extra)

Every module of the package is documented, not only those a package's ``__all__`` names; the docstrings are
Google style (``Args:``, ``Returns:``, ``Raises:``). A warning — a module that does not import, a docstring
pdoc cannot parse, a cross-reference to nothing — is printed and makes the exit status 1, so that CI keeps
the reference clean. Modules of an optional extra that is not installed are not documented and are named.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import re
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def modules(package: str = "skillseq") -> tuple[list[str], list[str]]:
    """All importable module names of ``package``, and those skipped for a missing optional dependency."""
    found, skipped = [package], []
    root = importlib.import_module(package)
    for info in pkgutil.walk_packages(root.__path__, prefix=f"{package}."):
        if info.name.endswith(".__main__"):  # importing it would run the command line
            continue
        try:
            importlib.import_module(info.name)
        except ModuleNotFoundError as exc:
            if exc.name is not None and not exc.name.startswith(package):
                skipped.append(f"{info.name} (needs {exc.name})")
                continue
            raise
        found.append(info.name)
    return found, skipped


# Two pdoc messages that are not about the docstrings: every module is named explicitly (a package's
# ``__all__`` would hide the rest), so a package spec re-adds its submodules; and a ``typing.NamedTuple``'s
# generated ``__init__`` carries the module's postponed annotations (``np.ndarray``) into a namespace
# without ``np`` (the fields themselves are documented with their annotations).
_EXPECTED = (re.compile(r"The module specification '[\w.]+' adds a module named [\w.]+, but a module with this name "
                        r"has already been added"),
             re.compile(r"Error parsing type annotation ForwardRef\('np\.ndarray'\) for [\w.]+\.__init__\. "
                        r"Import of np failed"))


def _expected(warning: warnings.WarningMessage) -> bool:
    # the library's own warnings about likely user mistakes are not about the documentation either
    if warning.category.__module__.startswith("skillseq"):
        return True
    return any(pattern.match(str(warning.message)) for pattern in _EXPECTED)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "build" / "api", help="output folder (default build/api)")
    arguments = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT / "src"))
    import pdoc
    import pdoc.render

    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        names, skipped = modules()
        pdoc.render.configure(docformat="google", footer_text="skillseq", search=True)
        pdoc.pdoc(*names, output_directory=arguments.out)
    problems = [w for w in caught if not _expected(w)]
    for warning in problems:
        print(f"docs: warning: {warning.category.__name__}: {warning.message}", file=sys.stderr)
    for name in skipped:
        print(f"docs: not documented: {name}", file=sys.stderr)
    pages = len(list(arguments.out.rglob("*.html")))
    print(f"API reference: {len(names)} modules, {pages} pages -> {arguments.out} in {time.perf_counter() - start:.1f} s, "
          f"{len(problems)} warnings")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
