"""The synchronous stages a frame passes: body frame, segmenter, symbolizer, pose grid, body states,
snapping."""
