"""File handling at the edges: images (OpenImageIO), atomic writes. Numeric code never imports it."""
