"""afc_embedded.planning."""
