"""Per-contact values of one material-pair property (restitution, rolling friction, cohesion):
the one reader of a pair table for a contact set."""
import numpy as np

from . import _kernels


class PairValues:
    """Contact c's value of the pair property `name` (the model's table of that name, indexed
    by the two bodies' materials; a wall contact takes the wall's material, a drum's included),
    in a buffer that grows with the contact count."""

    def __init__(self, model, name: str):
        self.model = model
        self.name = name
        self._buffer = np.zeros(64)

    def of(self, contacts) -> np.ndarray:
        """The values of this step's contacts: a view of the buffer, valid until the next
        call."""
        c = contacts.count
        if self._buffer.shape[0] < c:
            self._buffer = np.zeros(2 * c)
        values = self._buffer[:c]
        model = self.model
        wall_material = contacts.wall_material if contacts.wall_material is not None \
            else model.walls.material
        _kernels.pair_values(contacts.body_a, contacts.body_b, contacts.wall, model.material,
                             wall_material, getattr(model, self.name), values)
        return values
