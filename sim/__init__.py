"""The digital twin: pymunk physics of Kilobots, parts and light; a synthetic overhead camera; emulated lamps."""
