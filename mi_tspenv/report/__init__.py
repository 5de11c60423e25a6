"""The evaluation library: evaluation, charts, tables, pictures, figures and the dashboard."""
