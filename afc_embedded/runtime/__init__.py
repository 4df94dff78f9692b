"""afc_embedded.runtime."""
