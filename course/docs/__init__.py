"""The generated blocks of the Markdown pages."""
