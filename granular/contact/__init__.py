"""Contact geometry: gaps, normals, tangent bases and persistent contact ids."""
from .contacts import ContactSet, ContactFinder, cylinder_keys, match_previous, merge_kept

__all__ = ["ContactSet", "ContactFinder", "cylinder_keys", "match_previous", "merge_kept"]
