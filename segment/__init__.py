"""segment: stopping detector and stroke segmentation (imports mocap only)."""
