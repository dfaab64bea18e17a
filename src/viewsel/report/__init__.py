"""Pictures of a run and the page that shows them (summarize writes them; tools reuse the figure helpers)."""
