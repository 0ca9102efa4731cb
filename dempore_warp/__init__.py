"""dempore_warp: coupled DEM / pore-network two-phase flow in concrete, on NVIDIA Warp."""

__version__ = "0.1.0"
