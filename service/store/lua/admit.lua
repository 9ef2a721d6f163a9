-- Admit a new session into its tenant's index: the quota's one atomic step
-- (service/store/redis.py).
--
-- The index is a sorted set of the tenant's session ids, scored by the wall-clock time its
-- entry was last written (admission, then refreshed by the store every half TTL while the
-- session is posted to). Every key this script touches is KEYS[1], in the tenant's slot. An
-- entry not refreshed since `stale_before` belongs to a session gone for sure (expired,
-- evicted or never stored) and is dropped first.
--
-- KEYS: index
-- ARGV: session now stale_before quota ttl_ms
-- -> {'ok'} | {'quota', held}

local index = KEYS[1]
local session, now, stale_before = ARGV[1], ARGV[2], ARGV[3]
local quota, ttl_ms = tonumber(ARGV[4]), tonumber(ARGV[5])

redis.call('ZREMRANGEBYSCORE', index, '-inf', '(' .. stale_before)
if not redis.call('ZSCORE', index, session) then
  local held = redis.call('ZCARD', index)
  if quota > 0 and held >= quota then return {'quota', held} end
end
redis.call('ZADD', index, now, session)
redis.call('PEXPIRE', index, ttl_ms)
return {'ok'}
