"""The haptic device model shared by the simulated surgeon (collection) and the constraint shield (execution)."""

HAND_STIFFNESS_N_PER_M = 150.0
"""Stiffness of the operator's hand holding the device: a force F displaces the command by F / k_h."""
DEVICE_MAX_FORCE_N = 3.3
"""Force limit of the haptic device (3D Systems Touch: 3.3 N)."""
DEVICE_MAX_STIFFNESS_N_PER_M = 1020.0
"""Stiffest spring the haptic device renders along z (3D Systems Touch: 1.02 N/mm)."""
