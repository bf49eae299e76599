"""The formation environment's parts: config, geometry, the env, rendering."""
