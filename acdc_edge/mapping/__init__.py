"""3D maps from depth: TSDF fusion (Open3D, an optional extra), surface metrics against
a reference, and a side-by-side render (numpy).

``pip install 'acdc-edge[map]'`` installs Open3D; nothing here imports it until a map is
fused or measured, so the runtime stays lean.
"""

from acdc_edge.mapping.mesh import Mesh
from acdc_edge.mapping.surface import SurfaceMetrics, surface_metrics

__all__ = ["Mesh", "SurfaceMetrics", "surface_metrics"]
