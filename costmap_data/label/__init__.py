"""Automatic labelling: the surveyed track projected into image-plane and top-down training targets."""
