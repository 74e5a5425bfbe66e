"""The live side: sources, codecs, the asyncio pipeline, sinks, workers, the fleet and the view."""
