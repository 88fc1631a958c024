"""Cross fields and field-aligned quad meshes (CrossField, QuadExtract nodes; docs/quad.md)."""
