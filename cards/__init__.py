"""Dataset and model card templates (jinja2), rendered by vtdata.cards."""
