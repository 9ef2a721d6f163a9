-- Append one frame to a session: the one atomic step of a posted frame (service/store/redis.py).
--
-- The session is one hash (every key this script touches is KEYS[1], so it runs in one slot):
-- `last` (the last accepted frame_index, as the decimal text Python sent), `n` (frames appended
-- since the session began: the ring position of the next one), the latest prediction,
-- `created_at`, `updated_at`, `predictions` (the window's answers, JSON) and, for ring slot
-- i = position mod capacity, `r<i>` (the frame's record without its embedding) and `e<i>` (its
-- embedding). Trimming to T is the ring: a frame overwrites the one T positions before it.
--
-- KEYS: session
-- ARGV: frame_index window_frames capacity ttl_ms probability uncertainty uncertain created_at updated_at predictions reindex_before frames...
--
-- `frames` are (record, embedding) pairs, oldest first: the new frame's only, or the whole
-- window's when the session vanished while its frame was computed (the reply `missing` asks
-- for them). `indexed` is when the session's entry in its tenant's index was last written; an
-- append past `reindex_before` (half a TTL later) or one that writes a vanished session again
-- answers `reindex` 1, and the store writes the entry again.
-- -> {'ok', reindex} | {'order', last} | {'missing'}

local session = KEYS[1]
local frame_index, window_frames = ARGV[1], tonumber(ARGV[2])
local capacity, ttl_ms = tonumber(ARGV[3]), tonumber(ARGV[4])
local probability, uncertainty, uncertain = ARGV[5], ARGV[6], ARGV[7]
local created_at, updated_at, predictions = ARGV[8], ARGV[9], ARGV[10]
local reindex_before = tonumber(ARGV[11])
local FIRST_FRAME = 12
local sent = (#ARGV - FIRST_FRAME + 1) / 2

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

local stored = redis.call('HMGET', session, 'last', 'n', 'indexed')
local last, n, indexed = stored[1], tonumber(stored[2]), stored[3]
if last and not after(frame_index, last) then
  -- A write (the TTL refreshed), so a WAIT that follows on this connection covers the stored
  -- frame this refusal acknowledges, as it covers an appended one.
  redis.call('PEXPIRE', session, ttl_ms)
  return {'order', last}
end
local reindex = 0
if not last then
  if window_frames > sent then return {'missing'} end
  redis.call('DEL', session)  -- a stray partial hash (written by something else) goes
  n = 0
  if window_frames > 1 then reindex = 1 end  -- a vanished session written again
  indexed = updated_at  -- a new session: its admission wrote the entry
elseif not indexed or tonumber(indexed) < reindex_before then
  reindex = 1
  indexed = updated_at
end
local fields = {
  'last', frame_index, 'probability', probability, 'uncertainty', uncertainty,
  'uncertain', uncertain, 'created_at', created_at, 'updated_at', updated_at,
  'predictions', predictions, 'indexed', indexed,
}
for k = FIRST_FRAME, #ARGV, 2 do
  local slot = n % capacity
  fields[#fields + 1] = 'r' .. slot
  fields[#fields + 1] = ARGV[k]
  fields[#fields + 1] = 'e' .. slot
  fields[#fields + 1] = ARGV[k + 1]
  n = n + 1
end
fields[#fields + 1] = 'n'
fields[#fields + 1] = n
redis.call('HSET', session, unpack(fields))
redis.call('PEXPIRE', session, ttl_ms)
return {'ok', reindex}
