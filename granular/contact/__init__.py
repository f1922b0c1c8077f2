"""Contact geometry: gaps, normals, tangent bases and persistent contact ids."""
from .contacts import (ContactSet, ContactFinder, cylinder_keys, left_out_overlap, match_previous,
                       merge_kept)

__all__ = ["ContactSet", "ContactFinder", "cylinder_keys", "left_out_overlap",
           "match_previous", "merge_kept"]
