"""rlverify's documentation tooling.

- :mod:`rlverify_docs.sphinx_ext` is the Sphinx extension: equation pages from the registry, the API
  reference from ``__all__``, math as MathML, and the traceability and completeness checks.
- :mod:`rlverify_docs.tests_ast`, :mod:`rlverify_docs.pages` and :mod:`rlverify_docs.trace` do not
  import Sphinx: the fast test tier checks traceability with them, without building the docs.
"""
