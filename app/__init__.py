"""insitu: robots that build and inspect on construction sites, as an async web service."""
