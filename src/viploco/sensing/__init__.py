"""Exteroception on the terrain tiles: depth camera (``camera``, ``depth``), scan dots
(``scandots``) and the depth benchmark (``benchmark``)."""
