"""afc_embedded.control."""
