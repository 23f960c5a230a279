"""Dense matching: PatchMatch multi-view stereo (our CPU kernel, or COLMAP's CUDA one)."""
