"""patterns: curvature compaction, PCA, knots, stroke patterns, retargeting, export (imports mocap, segment)."""
