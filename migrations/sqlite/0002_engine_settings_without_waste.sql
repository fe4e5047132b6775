-- Settings added with the engine that stops wasting trials (separation of suggestions, the
-- stagnation guard, the collision penalty scaled by the qualities seen, clipped or unclipped
-- sigma points). A study created before keeps the behaviour it was created with: suggestions
-- only distinct from pending points, no stagnation guard, the paper's absolute penalty,
-- unclipped sigma points. New studies get the new defaults (see the README).
UPDATE studies SET settings = json_set(
    settings,
    '$.sigma_points', 'unclipped',
    '$.min_separation', 0.0,
    '$.stagnation_jump', 0,
    '$.collision_penalty.scale', 'absolute'
)
WHERE json_extract(settings, '$.min_separation') IS NULL;
