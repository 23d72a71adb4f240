"""Tables and figures of the paper from a study: Markdown, CSV, LaTeX, JSON, HTML."""
