-- Append one frame to a session: the one atomic step of a posted frame (service/store/redis.py).
--
-- The session is one hash (every key this script touches is KEYS[1], so it runs in one slot):
-- `last` (the last accepted frame_index, as the decimal text Python sent), `n` (frames appended
-- since the session began: the ring position of the next one), the latest prediction,
-- `created_at`, `updated_at`, `indexed` (when the session's entry in its tenant's index was last
-- written) and, for ring slot i = position mod capacity, `r<i>` (the frame's record without its
-- embedding), `e<i>` (its embedding), `i<i>` (its frame_index) and `p<i>` (what it was answered:
-- frame_index, probability, uncertainty, uncertain). Trimming to T is the ring: a frame
-- overwrites the one T positions before it.
--
-- KEYS: session
-- ARGV: frame_index continues capacity ttl_ms probability uncertainty uncertain created_at updated_at reindex_before record embedding
--
-- `continues` is 1 when the frame extends a session read from the store; if that session is
-- gone (expired or evicted while the frame was computed), the frame starts it again alone. An
-- append past `reindex_before` (half a TTL after `indexed`), or one that starts a vanished
-- session again, answers `reindex` 1, and the store writes the index entry again.
-- -> {'ok', reindex} | {'order', last}

local session = KEYS[1]
local frame_index, continues = ARGV[1], ARGV[2] == '1'
local capacity, ttl_ms = tonumber(ARGV[3]), tonumber(ARGV[4])
local probability, uncertainty, uncertain = ARGV[5], ARGV[6], ARGV[7]
local created_at, updated_at, reindex_before = ARGV[8], ARGV[9], tonumber(ARGV[10])
local record, embedding = ARGV[11], ARGV[12]

-- Canonical decimal digits (no sign, no leading zero) order by their length, then by two parts
-- of at most 10 digits, each exact as a Lua number (a double is exact only up to 2^53, and
-- indices go up to 2^63 - 1).
local function after(a, b)
  if #a ~= #b then return #a > #b end
  local cut = #a - 9
  if cut <= 0 then return tonumber(a) > tonumber(b) end
  local high_a, high_b = tonumber(string.sub(a, 1, cut)), tonumber(string.sub(b, 1, cut))
  if high_a ~= high_b then return high_a > high_b end
  return tonumber(string.sub(a, cut + 1)) > tonumber(string.sub(b, cut + 1))
end

-- HGET, not HMGET: the store's read of a window is its one HMGET (a benchmark counts round trips
-- by command).
local last = redis.call('HGET', session, 'last')
if last and not after(frame_index, last) then
  -- A write (the TTL refreshed), so a WAIT that follows on this connection covers the stored
  -- frame this refusal acknowledges, as it covers an appended one.
  redis.call('PEXPIRE', session, ttl_ms)
  return {'order', last}
end
local n = tonumber(redis.call('HGET', session, 'n'))
local indexed = redis.call('HGET', session, 'indexed')
local reindex = 0
if not last then
  redis.call('DEL', session)  -- a stray partial hash (written by something else) goes
  n = 0
  if continues then reindex = 1 end  -- a vanished session, started again by this frame
  indexed = updated_at  -- a new session: its admission wrote the entry
elseif not indexed or tonumber(indexed) < reindex_before then
  reindex = 1
  indexed = updated_at
end
local slot = n % capacity
redis.call('HSET', session,
  'last', frame_index, 'n', n + 1, 'probability', probability, 'uncertainty', uncertainty,
  'uncertain', uncertain, 'created_at', created_at, 'updated_at', updated_at,
  'indexed', indexed, 'r' .. slot, record, 'e' .. slot, embedding, 'i' .. slot, frame_index,
  'p' .. slot, frame_index .. ',' .. probability .. ',' .. uncertainty .. ',' .. uncertain)
redis.call('PEXPIRE', session, ttl_ms)
return {'ok', reindex}
