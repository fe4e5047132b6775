-- The bowl-shaped prior mean (settings.prior_mean_depth). A study created before keeps the
-- model it was created with: the paper's zero prior mean. New studies get the new default (see
-- the README).
UPDATE studies SET settings = (settings::jsonb || '{"prior_mean_depth": 0.0}'::jsonb)::text
WHERE NOT (settings::jsonb ? 'prior_mean_depth');
