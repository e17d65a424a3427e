"""The lecture slides: deck sources, an offline HTML builder and figures made by the reference code.

Build with ``python -m slides.build`` (see ``slides/README.md``).
"""
