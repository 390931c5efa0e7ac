"""The package version, at the bottom of the layers so that any module may read it (the root
`dynsurf/__init__.py` is the library's front door above every layer: nothing inside the
package imports it)."""

__version__ = "0.1.0"
