"""pytest-benchmark measurements (``nox -s bench``); a package so that one benchmark module can
reuse another's configurations."""
