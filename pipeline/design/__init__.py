"""Stages 6-7: cover (one grasp for all parts, or the exact minimum cover; a physics rank),
design (the gripper, its placements re-verified from the meshes, their physics) and the
export to glTF and STEP."""
