"""afc_embedded.protocol."""
