"""Per-env terrain tiles (boxes + ground plane), geometric queries and the curriculum.

Modules: ``types`` (TerrainType, NUM_LEVELS), ``tiles`` (Terrain, TerrainConfig, generate,
spawn_pose), ``queries`` (surface_height, on_edge, inside_any_box), ``curriculum``.
"""
