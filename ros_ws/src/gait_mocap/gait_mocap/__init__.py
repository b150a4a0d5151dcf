"""Motion capture: BVH/C3D readers, sagittal angles, gait events, step plans, playback node."""
