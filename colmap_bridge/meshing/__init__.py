"""Fused cloud -> trimmed, manifold Poisson mesh."""
from .mesh import MeshingOptions, mesh_cloud, poisson_depth
from .topology import TopologyReport, check_topology

__all__ = ["MeshingOptions", "TopologyReport", "check_topology", "mesh_cloud", "poisson_depth"]
