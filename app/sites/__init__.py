"""Sites and the markers surveyed in each site's building frame."""
