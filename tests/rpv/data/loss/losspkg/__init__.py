"""A task package for the keyword-resolution test: ``losspkg.echo`` lives in ``losspkg.nodes``."""
