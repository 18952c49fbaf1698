"""The paper's training recipes as strict YAML files (read by ``uplift.recipe.load_recipe``)."""
