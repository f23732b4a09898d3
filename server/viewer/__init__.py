"""The 3D viewer: a viser server inside the API process, on its own port.

It reads the database and the blob store through ``storage`` and shows, in the camera frame of the
recording (OpenCV axes, so the scene's up direction is ``-y``):

- a demonstration: the point cloud of the selected frame in colour (the start frame first), mask
  pixels tinted (object blue, secondary amber, hand magenta); for an extracted trajectory the
  object's points moved along it, the object's coordinate frames at every sampled frame, the path
  of its origin and the hand position (TRAJ ``hand_in_object``);
- a warp result: the live point cloud, the object-anchored, secondary-anchored and blended paths
  (blue, amber, green), the demo object's points carried along the blended path, the warped hand;
  from the latest run of that warp (when its document stores them) the grasp candidates, the chosen
  grasp and the Panda along the joint trajectory with a time slider.

GUI controls select the demo/trajectory/warp, step through frames and trajectory steps, and mark the
current frame bad or good -- written to the database, so the web page shows it after a reload.

Modules: ``handle`` (start_viewer, ViewerHandle), ``app`` (the selection and the GUI callbacks),
``controls`` (the GUI widgets), ``demo_layer`` / ``warp_layer`` / ``robot`` (what each scene layer
draws), ``scene`` (named nodes, colours, pose helpers), ``data`` (database and blob reads).
"""

from server.viewer.handle import ViewerHandle, start_viewer
from server.viewer.scene import COLORS

__all__ = ["ViewerHandle", "start_viewer", "COLORS"]
