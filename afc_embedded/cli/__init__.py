"""afc_embedded.cli."""
