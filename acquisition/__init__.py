"""From uploaded files (RAW, posterised images, sidecars) to calibrated measurements and contours."""
