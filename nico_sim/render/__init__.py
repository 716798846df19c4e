"""Everything that turns the scene into pixels: camera settings and geometry, the eye and
teacher cameras, the renderers, the table backdrop, the ground-truth boxes, frame clips."""
