"""edge: detection of euro pallet loads from PMD depth images, as an industrial appliance."""

__version__ = "0.1.0"
