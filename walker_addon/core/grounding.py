"""The paper's grounding (§3.1): move the body vertically so the support point meets the ground."""

import numpy as np

CONTACT_ROLES = ("left_heel", "left_toe", "right_heel", "right_toe")


def ground_offsets(points, ground_z):
    """Vertical body offsets (F,) and the support contact index (F,) for each frame.

    points: (F, 4, 3) contact points with the body at offset 0; ground_z: (F, 4) terrain height
    under each. The support point is the one nearest the ground (the lowest relative to the
    terrain under it), so it lands exactly and no other contact point ends up below the surface.
    """
    gap = points[:, :, 2] - ground_z
    support = np.argmin(gap, axis=1)
    return -gap[np.arange(len(gap)), support], support
