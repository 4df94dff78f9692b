"""afc_embedded.estimation."""
