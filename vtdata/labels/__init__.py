"""Self-supervised labels computed from an episode's recorded arrays (numpy only).

- flow: the optical flow the action causes, from the bodies' poses (kinematics).
- contact: contact in the next control cycle, from the F/T stream.
- alignment: a time-misaligned partner frame for every frame.
"""

from vtdata.labels.alignment import AlignmentParams, episode_partners, misaligned_partners
from vtdata.labels.contact import ContactParams, agreement, contact_from_ft, contact_next
from vtdata.labels.flow import flow_from_kinematics, photometric_error, warp_backward

__all__ = [
    "AlignmentParams",
    "ContactParams",
    "agreement",
    "contact_from_ft",
    "contact_next",
    "episode_partners",
    "flow_from_kinematics",
    "misaligned_partners",
    "photometric_error",
    "warp_backward",
]
