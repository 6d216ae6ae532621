"""i3dslam: localize a low-cost 360-degree camera in a prior LiDAR map (i3dLoc + iSAM2)."""

__version__ = "0.1.0"
