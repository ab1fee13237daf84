"""The ground station's pure core: the command language, pre-flight checks and missions."""
