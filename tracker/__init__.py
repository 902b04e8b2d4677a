"""tracker: markerless multi-camera human motion tracking from extremal contours.

Implements Knossow, Ronfard, Horaud and Devernay, "Tracking with the kinematics of
extremal contours" (ACCV 2006) on top of Pinocchio. Importing the package has no
side effects; submodules are imported where used.
"""

__version__ = "0.1.0"
