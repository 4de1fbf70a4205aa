"""Text prompts for semantic matchers: selecting and tuning them."""
