"""MJCF assets of the BWS device (bws.xml, scene.xml); see README.md here."""
