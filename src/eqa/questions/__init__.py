"""Questions: functional programs over a house, templates as data, entropy filter, vocabularies."""
