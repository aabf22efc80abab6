"""Pictures of shapes, trees and correspondences (PNG and interactive HTML)."""
