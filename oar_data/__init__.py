"""Readers for the real 3RScan v2 / 3DSSG formats, the sample-scan generator, geometry and the zarr shards."""
