"""The perceptual appearance space (C-bar^2, D_C) and the study pipeline that made it."""
