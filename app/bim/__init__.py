"""BIM models (IFC) and the checklist items taken from them."""
