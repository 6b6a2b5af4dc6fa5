"""Evaluation: the paper's score, breakdowns, reprojection of image-plane maps, ablation, figures, report."""
