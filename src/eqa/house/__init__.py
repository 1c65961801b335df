"""Houses: data model, catalogue, generator, occupancy grid, mesh and export (no rendering)."""
