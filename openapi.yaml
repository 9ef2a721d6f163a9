openapi: 3.1.0
info:
  title: CURVE risk service
  description: |
    Online collision-risk inference with CURVE (uncertainty-guided sparse scene graphs).

    Post a client's detections frame by frame to `/v1/sessions/{session_id}/frames`; the service keeps
    a rolling window of the last T frames per session and answers with the collision probability,
    the predictive uncertainty and the sparse scene graph the model reasoned over. `/v1/predict`
    does the same for a window sent at once. Errors are `application/problem+json` (RFC 9457) with
    a `urn:curve:problem:*` type. Configuration: `CURVE_*` environment variables.
  version: 1.0.0
paths:
  /v1/sessions:
    get:
      tags:
      - sessions
      summary: The caller's sessions, most recently posted first
      operationId: sessions-list_sessions
      security:
      - APIKeyHeader: []
      - HTTPBearer: []
      parameters:
      - name: limit
        in: query
        required: false
        schema:
          type: integer
          maximum: 1000
          minimum: 1
          description: most sessions listed
          default: 100
          title: Limit
        description: most sessions listed
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/SessionList'
        '400':
          description: 'Malformed request: the body is not JSON, or not UTF-8 (UTF-16 and UTF-32 are refused);
            or, with keys set, more than one API key header (WWW-Authenticate: invalid_request)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No API key, or an unknown one (CURVE_API_KEYS or CURVE_API_KEY_FILE is set)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: 'Invalid input: unknown category, non-finite number, bad box, too many detections,
            bad session id'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Overloaded, session capacity reached, session store unavailable, not ready, or
            shutting down (Retry-After)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
  /v1/sessions/{session_id}/predictions:
    get:
      tags:
      - sessions
      summary: What each frame of a session's window was answered
      operationId: sessions-get_predictions
      security:
      - APIKeyHeader: []
      - HTTPBearer: []
      parameters:
      - name: session_id
        in: path
        required: true
        schema:
          type: string
          minLength: 1
          maxLength: 128
          pattern: ^[A-Za-z0-9._:-]{1,128}$
          description: 1-128 characters of [A-Za-z0-9._:-]
          examples:
          - car-42
          title: Session Id
        description: 1-128 characters of [A-Za-z0-9._:-]
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/SessionPredictions'
        '400':
          description: 'Malformed request: the body is not JSON, or not UTF-8 (UTF-16 and UTF-32 are refused);
            or, with keys set, more than one API key header (WWW-Authenticate: invalid_request)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No API key, or an unknown one (CURVE_API_KEYS or CURVE_API_KEY_FILE is set)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Unknown session (or, under /v2, unknown model or version)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: 'Invalid input: unknown category, non-finite number, bad box, too many detections,
            bad session id'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Overloaded, session capacity reached, session store unavailable, not ready, or
            shutting down (Retry-After)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
  /v1/sessions/{session_id}/frames:
    post:
      tags:
      - sessions
      summary: Post one frame; get the window's prediction
      description: |-
        The first frame creates the session; later ones need a higher ``frame_index``.

        While the server drains (SIGTERM), existing sessions are served and a new one is 503.
      operationId: sessions-post_frame
      security:
      - APIKeyHeader: []
      - HTTPBearer: []
      parameters:
      - name: session_id
        in: path
        required: true
        schema:
          type: string
          minLength: 1
          maxLength: 128
          pattern: ^[A-Za-z0-9._:-]{1,128}$
          description: 1-128 characters of [A-Za-z0-9._:-]
          examples:
          - car-42
          title: Session Id
        description: 1-128 characters of [A-Za-z0-9._:-]
      - name: include_graph
        in: query
        required: false
        schema:
          type: boolean
          description: false omits the graph
          default: true
          title: Include Graph
        description: false omits the graph
      - name: x-request-timeout
        in: header
        required: false
        schema:
          anyOf:
          - type: number
            exclusiveMinimum: 0
          - type: 'null'
          description: seconds this request may take; shortens CURVE_REQUEST_TIMEOUT_S
          title: X-Request-Timeout
        description: seconds this request may take; shortens CURVE_REQUEST_TIMEOUT_S
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/FrameResponse'
        '400':
          description: 'Malformed request: the body is not JSON, or not UTF-8 (UTF-16 and UTF-32 are refused);
            or, with keys set, more than one API key header (WWW-Authenticate: invalid_request)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No API key, or an unknown one (CURVE_API_KEYS or CURVE_API_KEY_FILE is set)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Body larger than CURVE_MAX_BODY_BYTES
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: 'Invalid input: unknown category, non-finite number, bad box, too many detections,
            bad session id'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '409':
          description: frame_index not after the session's last frame
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: Too many requests pending for this session; or, for a new session, the tenant already
            holds CURVE_TENANT_MAX_SESSIONS sessions (Retry-After)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
        '503':
          description: Overloaded, session capacity reached, session store unavailable, not ready, or
            shutting down (Retry-After)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/FrameIn'
  /v1/sessions/{session_id}:
    get:
      tags:
      - sessions
      summary: A session's window and latest prediction
      operationId: sessions-get_session
      security:
      - APIKeyHeader: []
      - HTTPBearer: []
      parameters:
      - name: session_id
        in: path
        required: true
        schema:
          type: string
          minLength: 1
          maxLength: 128
          pattern: ^[A-Za-z0-9._:-]{1,128}$
          description: 1-128 characters of [A-Za-z0-9._:-]
          examples:
          - car-42
          title: Session Id
        description: 1-128 characters of [A-Za-z0-9._:-]
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/SessionInfo'
        '400':
          description: 'Malformed request: the body is not JSON, or not UTF-8 (UTF-16 and UTF-32 are refused);
            or, with keys set, more than one API key header (WWW-Authenticate: invalid_request)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No API key, or an unknown one (CURVE_API_KEYS or CURVE_API_KEY_FILE is set)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Unknown session (or, under /v2, unknown model or version)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: 'Invalid input: unknown category, non-finite number, bad box, too many detections,
            bad session id'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Overloaded, session capacity reached, session store unavailable, not ready, or
            shutting down (Retry-After)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
    delete:
      tags:
      - sessions
      summary: End a session
      operationId: sessions-delete_session
      security:
      - APIKeyHeader: []
      - HTTPBearer: []
      parameters:
      - name: session_id
        in: path
        required: true
        schema:
          type: string
          minLength: 1
          maxLength: 128
          pattern: ^[A-Za-z0-9._:-]{1,128}$
          description: 1-128 characters of [A-Za-z0-9._:-]
          examples:
          - car-42
          title: Session Id
        description: 1-128 characters of [A-Za-z0-9._:-]
      responses:
        '204':
          description: Successful Response
        '400':
          description: 'Malformed request: the body is not JSON, or not UTF-8 (UTF-16 and UTF-32 are refused);
            or, with keys set, more than one API key header (WWW-Authenticate: invalid_request)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No API key, or an unknown one (CURVE_API_KEYS or CURVE_API_KEY_FILE is set)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Unknown session (or, under /v2, unknown model or version)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: 'Invalid input: unknown category, non-finite number, bad box, too many detections,
            bad session id'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '429':
          description: Too many requests pending for this session; or, for a new session, the tenant already
            holds CURVE_TENANT_MAX_SESSIONS sessions (Retry-After)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
        '503':
          description: Overloaded, session capacity reached, session store unavailable, not ready, or
            shutting down (Retry-After)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
  /v1/sessions/{session_id}/graph:
    get:
      tags:
      - sessions
      summary: The sparse graphs of a session's window, with statistics
      operationId: sessions-get_graph
      security:
      - APIKeyHeader: []
      - HTTPBearer: []
      parameters:
      - name: session_id
        in: path
        required: true
        schema:
          type: string
          minLength: 1
          maxLength: 128
          pattern: ^[A-Za-z0-9._:-]{1,128}$
          description: 1-128 characters of [A-Za-z0-9._:-]
          examples:
          - car-42
          title: Session Id
        description: 1-128 characters of [A-Za-z0-9._:-]
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/SessionGraph'
        '400':
          description: 'Malformed request: the body is not JSON, or not UTF-8 (UTF-16 and UTF-32 are refused);
            or, with keys set, more than one API key header (WWW-Authenticate: invalid_request)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No API key, or an unknown one (CURVE_API_KEYS or CURVE_API_KEY_FILE is set)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Unknown session (or, under /v2, unknown model or version)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: 'Invalid input: unknown category, non-finite number, bad box, too many detections,
            bad session id'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Overloaded, session capacity reached, session store unavailable, not ready, or
            shutting down (Retry-After)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
  /v1/predict:
    post:
      tags:
      - predict
      summary: Predict over a window of frames without a session
      operationId: predict-predict
      security:
      - APIKeyHeader: []
      - HTTPBearer: []
      parameters:
      - name: x-request-timeout
        in: header
        required: false
        schema:
          anyOf:
          - type: number
            exclusiveMinimum: 0
          - type: 'null'
          description: seconds this request may take; shortens CURVE_REQUEST_TIMEOUT_S
          title: X-Request-Timeout
        description: seconds this request may take; shortens CURVE_REQUEST_TIMEOUT_S
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/PredictResponse'
        '400':
          description: 'Malformed request: the body is not JSON, or not UTF-8 (UTF-16 and UTF-32 are refused);
            or, with keys set, more than one API key header (WWW-Authenticate: invalid_request)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No API key, or an unknown one (CURVE_API_KEYS or CURVE_API_KEY_FILE is set)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '413':
          description: Body larger than CURVE_MAX_BODY_BYTES
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '422':
          description: 'Invalid input: unknown category, non-finite number, bad box, too many detections,
            bad session id'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Overloaded, session capacity reached, session store unavailable, not ready, or
            shutting down (Retry-After)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/PredictRequest'
  /v1/model:
    get:
      tags:
      - model
      summary: Name, version, sha256, window, config and reference of the checkpoint
      operationId: model-get_model
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ModelInfo'
        '400':
          description: 'Malformed request: the body is not JSON, or not UTF-8 (UTF-16 and UTF-32 are refused);
            or, with keys set, more than one API key header (WWW-Authenticate: invalid_request)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No API key, or an unknown one (CURVE_API_KEYS or CURVE_API_KEY_FILE is set)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Overloaded, session capacity reached, session store unavailable, not ready, or
            shutting down (Retry-After)
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
      security:
      - APIKeyHeader: []
      - HTTPBearer: []
  /v2/models/{model_name}:
    get:
      tags:
      - oip
      summary: OIP model metadata
      operationId: oip-model_metadata
      security:
      - APIKeyHeader: []
      - HTTPBearer: []
      parameters:
      - name: model_name
        in: path
        required: true
        schema:
          type: string
          title: Model Name
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ModelMetadata'
        '400':
          description: 'Malformed request: the body is not JSON, or not UTF-8 (UTF-16 and UTF-32 are refused);
            or, with keys set, more than one API key header (WWW-Authenticate: invalid_request)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No API key, or an unknown one (CURVE_API_KEYS or CURVE_API_KEY_FILE is set)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Unknown session (or, under /v2, unknown model or version)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Overloaded, session capacity reached, session store unavailable, not ready, or
            shutting down (Retry-After)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
  /v2/models/{model_name}/versions/{model_version}:
    get:
      tags:
      - oip
      summary: OIP model metadata of one version
      operationId: oip-model_version_metadata
      security:
      - APIKeyHeader: []
      - HTTPBearer: []
      parameters:
      - name: model_name
        in: path
        required: true
        schema:
          type: string
          title: Model Name
      - name: model_version
        in: path
        required: true
        schema:
          type: string
          title: Model Version
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ModelMetadata'
        '400':
          description: 'Malformed request: the body is not JSON, or not UTF-8 (UTF-16 and UTF-32 are refused);
            or, with keys set, more than one API key header (WWW-Authenticate: invalid_request)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No API key, or an unknown one (CURVE_API_KEYS or CURVE_API_KEY_FILE is set)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Unknown session (or, under /v2, unknown model or version)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Overloaded, session capacity reached, session store unavailable, not ready, or
            shutting down (Retry-After)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
  /v2/models/{model_name}/ready:
    get:
      tags:
      - oip
      summary: OIP model readiness
      operationId: oip-model_ready
      security:
      - APIKeyHeader: []
      - HTTPBearer: []
      parameters:
      - name: model_name
        in: path
        required: true
        schema:
          type: string
          title: Model Name
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ModelReady'
        '400':
          description: 'Malformed request: the body is not JSON, or not UTF-8 (UTF-16 and UTF-32 are refused);
            or, with keys set, more than one API key header (WWW-Authenticate: invalid_request)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No API key, or an unknown one (CURVE_API_KEYS or CURVE_API_KEY_FILE is set)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Unknown session (or, under /v2, unknown model or version)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Overloaded, session capacity reached, session store unavailable, not ready, or
            shutting down (Retry-After)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
  /v2/models/{model_name}/versions/{model_version}/ready:
    get:
      tags:
      - oip
      summary: OIP readiness of one model version
      operationId: oip-model_version_ready
      security:
      - APIKeyHeader: []
      - HTTPBearer: []
      parameters:
      - name: model_name
        in: path
        required: true
        schema:
          type: string
          title: Model Name
      - name: model_version
        in: path
        required: true
        schema:
          type: string
          title: Model Version
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ModelReady'
        '400':
          description: 'Malformed request: the body is not JSON, or not UTF-8 (UTF-16 and UTF-32 are refused);
            or, with keys set, more than one API key header (WWW-Authenticate: invalid_request)'
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '401':
          description: No API key, or an unknown one (CURVE_API_KEYS or CURVE_API_KEY_FILE is set)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '404':
          description: Unknown session (or, under /v2, unknown model or version)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
        '503':
          description: Overloaded, session capacity reached, session store unavailable, not ready, or
            shutting down (Retry-After)
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
        '422':
          description: Validation Error
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HTTPValidationError'
  /health/live:
    get:
      tags:
      - health
      summary: The process is up and its inference worker alive
      description: 503 once the started worker has stopped (a restart is the fix), so probes see it.
      operationId: health-live
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Liveness'
        '503':
          description: Overloaded, session capacity reached, session store unavailable, not ready, or
            shutting down (Retry-After)
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /health/ready:
    get:
      tags:
      - health
      summary: Model loaded and session store reachable
      operationId: health-ready
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/Readiness'
        '503':
          description: Overloaded, session capacity reached, session store unavailable, not ready, or
            shutting down (Retry-After)
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v2:
    get:
      tags:
      - oip
      summary: OIP server metadata
      operationId: oip-server_metadata
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ServerMetadata'
  /v2/health/live:
    get:
      tags:
      - oip
      summary: OIP liveness
      operationId: oip-server_live
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ServerLive'
        '503':
          description: Overloaded, session capacity reached, session store unavailable, not ready, or
            shutting down (Retry-After)
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /v2/health/ready:
    get:
      tags:
      - oip
      summary: OIP readiness
      operationId: oip-server_ready
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ServerReady'
        '503':
          description: Overloaded, session capacity reached, session store unavailable, not ready, or
            shutting down (Retry-After)
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/Problem'
  /metrics:
    get:
      tags:
      - metrics
      summary: Prometheus metrics
      operationId: metrics-metrics
      responses:
        '200':
          description: Successful Response
          content:
            text/plain; version=1.0.0; charset=utf-8:
              schema:
                type: string
components:
  schemas:
    DetectionIn:
      properties:
        category:
          type: string
          enum:
          - ego_car
          - car
          - moto
          - bicycle
          - ped
          - lane
          - light
          - sign
          - road
          title: Category
          description: one of ego_car, car, moto, bicycle, ped, lane, light, sign, road
        bbox:
          prefixItems:
          - type: number
          - type: number
          - type: number
          - type: number
          type: array
          maxItems: 4
          minItems: 4
          title: Bbox
          description: '[xL, yT, xR, yB] in pixels; xR >= xL, yB >= yT; a box may stick out of the image
            by CURVE_BBOX_TOLERANCE of its size and is then clipped'
        track_id:
          anyOf:
          - type: integer
            maximum: 9.223372036854776e+18
            minimum: -9.223372036854776e+18
          - type: 'null'
          title: Track Id
          description: the detector's track id, echoed back
        score:
          anyOf:
          - type: number
          - type: 'null'
          title: Score
          description: detector confidence (not used by the model)
      type: object
      required:
      - category
      - bbox
      title: DetectionIn
      description: One detected object; ``bbox`` is ``[xL, yT, xR, yB]`` in pixels of the frame's image.
    FieldError:
      properties:
        loc:
          items:
            type: string
          type: array
          title: Loc
          description: where in the request, e.g. ['body', 'detections', '0']
        msg:
          type: string
          title: Msg
        type:
          type: string
          title: Type
          description: pydantic's error type, e.g. 'literal_error'
      type: object
      required:
      - loc
      - msg
      - type
      title: FieldError
    FrameGraph:
      properties:
        frame_index:
          type: integer
          title: Frame Index
        timestamp:
          anyOf:
          - type: number
          - type: 'null'
          title: Timestamp
        image:
          $ref: '#/components/schemas/ImageSize'
        nodes:
          items:
            $ref: '#/components/schemas/GraphNode'
          type: array
          title: Nodes
        edges:
          items:
            $ref: '#/components/schemas/GraphEdge'
          type: array
          title: Edges
      type: object
      required:
      - frame_index
      - image
      - nodes
      - edges
      title: FrameGraph
      description: The sparse scene graph the model reasoned over for one frame.
    FrameIn:
      properties:
        frame_index:
          type: integer
          maximum: 9.223372036854776e+18
          minimum: 0.0
          title: Frame Index
          description: strictly increasing per session
        timestamp:
          anyOf:
          - type: number
          - type: 'null'
          title: Timestamp
          description: seconds, echoed back
        image:
          $ref: '#/components/schemas/ImageSize'
        detections:
          items:
            $ref: '#/components/schemas/DetectionIn'
          type: array
          title: Detections
          description: at most CURVE_MAX_DETECTIONS
      type: object
      required:
      - frame_index
      - image
      title: FrameIn
      description: One frame of detections (the anchors are inserted by the service, never sent).
      examples:
      - detections:
        - bbox:
          - 600.0
          - 380.0
          - 760.0
          - 470.0
          category: car
          score: 0.91
          track_id: 7
        - bbox:
          - 1010.0
          - 350.0
          - 1050.0
          - 460.0
          category: ped
          score: 0.8
          track_id: 12
        frame_index: 0
        image:
          height: 720
          width: 1280
        timestamp: 0.0
    FramePrediction:
      properties:
        frame_index:
          type: integer
          title: Frame Index
        collision_probability:
          type: number
          maximum: 1.0
          minimum: 0.0
          title: Collision Probability
          description: calibrated probability that the window leads to ego contact, at the source domain's
            base rate (the model card states it)
        uncertainty:
          type: number
          minimum: 0.0
          title: Uncertainty
          description: 'aleatoric: mean over classes of exp(logvar / 2) of the logit head'
        uncertain:
          type: boolean
          title: Uncertain
          description: the expected error rate min(p, 1 - p) exceeds the checkpoint's stated level, or
            the shift score exceeds the source reference's 99th percentile
      type: object
      required:
      - frame_index
      - collision_probability
      - uncertainty
      - uncertain
      title: FramePrediction
    FrameResponse:
      properties:
        session_id:
          type: string
          title: Session Id
        frame_index:
          type: integer
          title: Frame Index
        window:
          $ref: '#/components/schemas/WindowInfo'
        collision_probability:
          type: number
          maximum: 1.0
          minimum: 0.0
          title: Collision Probability
          description: calibrated probability that the window leads to ego contact, at the source domain's
            base rate (the model card states it)
        uncertainty:
          type: number
          minimum: 0.0
          title: Uncertainty
          description: 'aleatoric: mean over classes of exp(logvar / 2) of the logit head'
        shift_score:
          anyOf:
          - type: number
            minimum: 0.0
          - type: 'null'
          title: Shift Score
          description: 'how far the window''s frames lie from the training distribution (the mean over
            its frames of a squared Mahalanobis distance per dimension, on the checkpoint''s shift features:
            for curve-v3 the node features'' per-frame mean, spread and count; the checkpoint''s reference
            gives its source quantiles, and above its 99th percentile the prediction is uncertain); null
            for a checkpoint without a shift density. The drift monitor watches it.'
        uncertain:
          type: boolean
          title: Uncertain
          description: the expected error rate min(p, 1 - p) exceeds the checkpoint's stated level, or
            the shift score exceeds the source reference's 99th percentile
        graph:
          anyOf:
          - $ref: '#/components/schemas/FrameGraph'
          - type: 'null'
          description: this frame's graph; null with include_graph=false
        model:
          $ref: '#/components/schemas/ModelRef'
      type: object
      required:
      - session_id
      - frame_index
      - window
      - collision_probability
      - uncertainty
      - shift_score
      - uncertain
      - graph
      - model
      title: FrameResponse
      examples:
      - collision_probability: 0.04
        frame_index: 0
        graph:
          edges:
          - score: 0.93
            sigma: 0.41
            source: 4
            target: 0
            type: 3
            weight: 0.62
          frame_index: 0
          image:
            height: 720
            width: 1280
          nodes:
          - anchor: true
            bbox:
            - 540.0
            - 620.0
            - 740.0
            - 720.0
            category: ego_car
            id: 0
            name: ego
          - anchor: false
            bbox:
            - 600.0
            - 380.0
            - 760.0
            - 470.0
            category: car
            id: 4
            track_id: 7
          timestamp: 0.0
        model:
          name: curve
          version: 3.1.0
        session_id: car-42
        shift_score: 0.82
        uncertain: false
        uncertainty: 0.35
        window:
          capacity: 10
          complete: false
          frames: 1
    GraphEdge:
      properties:
        source:
          type: integer
          title: Source
        target:
          type: integer
          title: Target
        type:
          type: integer
          title: Type
          description: relation type, argmax channel of the rectified mean
        score:
          type: number
          title: Score
          description: relation confidence s_ij
        sigma:
          type: number
          title: Sigma
          description: relation uncertainty sigma_ij
        weight:
          type: number
          title: Weight
          description: message weight of the edge in the RGCN
      type: object
      required:
      - source
      - target
      - type
      - score
      - sigma
      - weight
      title: GraphEdge
    GraphNode:
      properties:
        id:
          type: integer
          title: Id
          description: node index; edges refer to it (anchors first)
        category:
          type: string
          title: Category
        bbox:
          prefixItems:
          - type: number
          - type: number
          - type: number
          - type: number
          type: array
          maxItems: 4
          minItems: 4
          title: Bbox
          description: '[xL, yT, xR, yB] in pixels of the frame''s image, as the model saw it'
        anchor:
          type: boolean
          title: Anchor
          description: inserted by the service (ego car, lane references)
        track_id:
          anyOf:
          - type: integer
          - type: 'null'
          title: Track Id
        name:
          anyOf:
          - type: string
          - type: 'null'
          title: Name
          description: the anchor's name (null for detections)
      type: object
      required:
      - id
      - category
      - bbox
      - anchor
      title: GraphNode
    GraphStats:
      properties:
        avg_degree:
          type: number
          title: Avg Degree
          description: mean over frames of 2 E / N
        avg_edges:
          type: number
          title: Avg Edges
          description: mean kept edges per frame
        std_edges:
          type: number
          title: Std Edges
          description: population standard deviation of edges per frame
      type: object
      required:
      - avg_degree
      - avg_edges
      - std_edges
      title: GraphStats
      description: Graph metrics over frames (paper's Avg Deg, Avg Edges, Std Edges).
    HTTPValidationError:
      properties:
        detail:
          items:
            $ref: '#/components/schemas/ValidationError'
          type: array
          title: Detail
      type: object
      title: HTTPValidationError
    ImageSize:
      properties:
        width:
          type: integer
          maximum: 65535.0
          exclusiveMinimum: 0.0
          title: Width
          description: image width in pixels
        height:
          type: integer
          maximum: 65535.0
          exclusiveMinimum: 0.0
          title: Height
          description: image height in pixels
      type: object
      required:
      - width
      - height
      title: ImageSize
    Liveness:
      properties:
        status:
          type: string
          const: ok
          title: Status
          default: ok
      type: object
      title: Liveness
      examples:
      - status: ok
    ModelInfo:
      properties:
        name:
          type: string
          title: Name
        version:
          type: string
          title: Version
        sha256:
          type: string
          title: Sha256
          description: sha256 of the weights file, verified at load
        window:
          type: integer
          title: Window
          description: T, frames per rolling window
        config:
          additionalProperties: true
          type: object
          title: Config
          description: the checkpoint's CurveConfig
        reference:
          anyOf:
          - additionalProperties: true
            type: object
          - type: 'null'
          title: Reference
          description: reference distributions for drift and the uncertainty threshold
      type: object
      required:
      - name
      - version
      - sha256
      - window
      - config
      - reference
      title: ModelInfo
      examples:
      - config:
          graph_builder: curve
          tau: 0.9
          top_k: 3
          window: 10
        name: curve
        reference:
          n: 2086
          split: val
          uncertainty_threshold: 0.61
        sha256: 3b7e1f0c9a5d4e2b8c6f1a0d9e8b7c6a5f4e3d2c1b0a9f8e7d6c5b4a3f2e1d0c
        version: 1.0.0
        window: 10
    ModelMetadata:
      properties:
        name:
          type: string
          title: Name
        versions:
          items:
            type: string
          type: array
          title: Versions
        platform:
          type: string
          title: Platform
        inputs:
          items:
            $ref: '#/components/schemas/TensorMetadata'
          type: array
          title: Inputs
        outputs:
          items:
            $ref: '#/components/schemas/TensorMetadata'
          type: array
          title: Outputs
      type: object
      required:
      - name
      - versions
      - platform
      - inputs
      - outputs
      title: ModelMetadata
      description: 'The model as OIP clients see it: versions, platform and its tensors.'
      examples:
      - inputs:
        - datatype: FP32
          name: object_features
          shape:
          - -1
          - -1
          - 15
        name: curve
        outputs:
        - datatype: FP32
          name: collision_probability
          shape:
          - -1
        platform: pytorch
        versions:
        - 1.0.0
    ModelReady:
      properties:
        name:
          type: string
          title: Name
        ready:
          type: boolean
          title: Ready
      type: object
      required:
      - name
      - ready
      title: ModelReady
    ModelRef:
      properties:
        name:
          type: string
          title: Name
        version:
          type: string
          title: Version
      type: object
      required:
      - name
      - version
      title: ModelRef
    PredictRequest:
      properties:
        frames:
          items:
            $ref: '#/components/schemas/FrameIn'
          type: array
          minItems: 1
          title: Frames
          description: 1..T frames, oldest first, strictly increasing frame_index
      type: object
      required:
      - frames
      title: PredictRequest
      examples:
      - frames:
        - detections:
          - bbox:
            - 600.0
            - 380.0
            - 760.0
            - 470.0
            category: car
            score: 0.91
            track_id: 7
          - bbox:
            - 1010.0
            - 350.0
            - 1050.0
            - 460.0
            category: ped
            score: 0.8
            track_id: 12
          frame_index: 0
          image:
            height: 720
            width: 1280
          timestamp: 0.0
    PredictResponse:
      properties:
        collision_probability:
          type: number
          maximum: 1.0
          minimum: 0.0
          title: Collision Probability
          description: calibrated probability that the window leads to ego contact, at the source domain's
            base rate (the model card states it)
        uncertainty:
          type: number
          minimum: 0.0
          title: Uncertainty
          description: 'aleatoric: mean over classes of exp(logvar / 2) of the logit head'
        shift_score:
          anyOf:
          - type: number
            minimum: 0.0
          - type: 'null'
          title: Shift Score
          description: 'how far the window''s frames lie from the training distribution (the mean over
            its frames of a squared Mahalanobis distance per dimension, on the checkpoint''s shift features:
            for curve-v3 the node features'' per-frame mean, spread and count; the checkpoint''s reference
            gives its source quantiles, and above its 99th percentile the prediction is uncertain); null
            for a checkpoint without a shift density. The drift monitor watches it.'
        uncertain:
          type: boolean
          title: Uncertain
          description: the expected error rate min(p, 1 - p) exceeds the checkpoint's stated level, or
            the shift score exceeds the source reference's 99th percentile
        window:
          $ref: '#/components/schemas/WindowInfo'
        frames:
          items:
            $ref: '#/components/schemas/FrameGraph'
          type: array
          title: Frames
        stats:
          $ref: '#/components/schemas/GraphStats'
        model:
          $ref: '#/components/schemas/ModelRef'
      type: object
      required:
      - collision_probability
      - uncertainty
      - shift_score
      - uncertain
      - window
      - frames
      - stats
      - model
      title: PredictResponse
      examples:
      - collision_probability: 0.04
        frames:
        - edges:
          - score: 0.93
            sigma: 0.41
            source: 4
            target: 0
            type: 3
            weight: 0.62
          frame_index: 0
          image:
            height: 720
            width: 1280
          nodes:
          - anchor: true
            bbox:
            - 540.0
            - 620.0
            - 740.0
            - 720.0
            category: ego_car
            id: 0
            name: ego
          - anchor: false
            bbox:
            - 600.0
            - 380.0
            - 760.0
            - 470.0
            category: car
            id: 4
            track_id: 7
          timestamp: 0.0
        model:
          name: curve
          version: 3.1.0
        shift_score: 0.82
        stats:
          avg_degree: 0.4
          avg_edges: 1.0
          std_edges: 0.0
        uncertain: false
        uncertainty: 0.35
        window:
          capacity: 10
          complete: false
          frames: 1
    Problem:
      properties:
        type:
          type: string
          title: Type
          description: machine-readable error class
        title:
          type: string
          title: Title
          description: fixed summary of the class
        status:
          type: integer
          title: Status
        detail:
          type: string
          title: Detail
          description: what was wrong with this request
        instance:
          type: string
          title: Instance
          description: the request path
        errors:
          anyOf:
          - items:
              $ref: '#/components/schemas/FieldError'
            type: array
          - type: 'null'
          title: Errors
          description: validation errors (422 only)
      additionalProperties: true
      type: object
      required:
      - type
      - title
      - status
      - detail
      - instance
      title: Problem
      description: '``application/problem+json``; ``type`` is one ``urn:curve:problem:*`` URI per class.'
      examples:
      - detail: frame_index 3 is not after the session's last frame 5
        instance: /v1/sessions/car-42/frames
        last_frame_index: 5
        status: 409
        title: Frame out of order
        type: urn:curve:problem:frame-out-of-order
    Readiness:
      properties:
        status:
          type: string
          const: ready
          title: Status
          default: ready
        checks:
          additionalProperties:
            type: boolean
          type: object
          title: Checks
      type: object
      required:
      - checks
      title: Readiness
      examples:
      - checks:
          model: true
          store: true
        status: ready
    ServerLive:
      properties:
        live:
          type: boolean
          title: Live
      type: object
      required:
      - live
      title: ServerLive
    ServerMetadata:
      properties:
        name:
          type: string
          title: Name
        version:
          type: string
          title: Version
        extensions:
          items:
            type: string
          type: array
          title: Extensions
          description: protocol extensions this server supports
      type: object
      required:
      - name
      - version
      - extensions
      title: ServerMetadata
    ServerReady:
      properties:
        ready:
          type: boolean
          title: Ready
      type: object
      required:
      - ready
      title: ServerReady
    SessionGraph:
      properties:
        session_id:
          type: string
          title: Session Id
        window:
          $ref: '#/components/schemas/WindowInfo'
        frames:
          items:
            $ref: '#/components/schemas/FrameGraph'
          type: array
          title: Frames
          description: the window's graphs, oldest first
        stats:
          $ref: '#/components/schemas/GraphStats'
      type: object
      required:
      - session_id
      - window
      - frames
      - stats
      title: SessionGraph
      examples:
      - frames:
        - edges:
          - score: 0.93
            sigma: 0.41
            source: 4
            target: 0
            type: 3
            weight: 0.62
          frame_index: 0
          image:
            height: 720
            width: 1280
          nodes:
          - anchor: true
            bbox:
            - 540.0
            - 620.0
            - 740.0
            - 720.0
            category: ego_car
            id: 0
            name: ego
          - anchor: false
            bbox:
            - 600.0
            - 380.0
            - 760.0
            - 470.0
            category: car
            id: 4
            track_id: 7
          timestamp: 0.0
        session_id: car-42
        stats:
          avg_degree: 0.4
          avg_edges: 1.0
          std_edges: 0.0
        window:
          capacity: 10
          complete: false
          frames: 1
    SessionInfo:
      properties:
        session_id:
          type: string
          title: Session Id
        window:
          $ref: '#/components/schemas/WindowInfo'
        last_frame_index:
          type: integer
          title: Last Frame Index
        collision_probability:
          type: number
          title: Collision Probability
        uncertainty:
          type: number
          title: Uncertainty
        uncertain:
          type: boolean
          title: Uncertain
      type: object
      required:
      - session_id
      - window
      - last_frame_index
      - collision_probability
      - uncertainty
      - uncertain
      title: SessionInfo
      examples:
      - collision_probability: 0.71
        last_frame_index: 57
        session_id: car-42
        uncertain: false
        uncertainty: 0.44
        window:
          capacity: 10
          complete: true
          frames: 10
    SessionList:
      properties:
        sessions:
          items:
            $ref: '#/components/schemas/SessionSummary'
          type: array
          title: Sessions
          description: the caller's tenant's live sessions, most recently posted first
        limit:
          type: integer
          title: Limit
          description: at most this many are listed
      type: object
      required:
      - sessions
      - limit
      title: SessionList
      examples:
      - limit: 100
        sessions:
        - idle_s: 0.8
          session_id: car-42
        - idle_s: 41.2
          session_id: car-7
    SessionPredictions:
      properties:
        session_id:
          type: string
          title: Session Id
        window:
          $ref: '#/components/schemas/WindowInfo'
        predictions:
          items:
            $ref: '#/components/schemas/FramePrediction'
          type: array
          title: Predictions
          description: what each frame's POST answered, for the frames the window holds, oldest first
            (the graphs of GET /v1/sessions/{session_id}/graph are of the same frames)
      type: object
      required:
      - session_id
      - window
      - predictions
      title: SessionPredictions
      examples:
      - predictions:
        - collision_probability: 0.012
          frame_index: 0
          uncertain: false
          uncertainty: 0.38
        - collision_probability: 0.013
          frame_index: 1
          uncertain: false
          uncertainty: 0.4
        session_id: car-42
        window:
          capacity: 10
          complete: false
          frames: 2
    SessionSummary:
      properties:
        session_id:
          type: string
          title: Session Id
        idle_s:
          type: number
          minimum: 0.0
          title: Idle S
          description: seconds since the session's last frame
      type: object
      required:
      - session_id
      - idle_s
      title: SessionSummary
    TensorMetadata:
      properties:
        name:
          type: string
          title: Name
        datatype:
          type: string
          title: Datatype
          description: OIP datatype, e.g. FP32, INT64, BOOL
        shape:
          items:
            type: integer
          type: array
          title: Shape
          description: -1 for a dimension of variable size
      type: object
      required:
      - name
      - datatype
      - shape
      title: TensorMetadata
    ValidationError:
      properties:
        loc:
          items:
            anyOf:
            - type: string
            - type: integer
          type: array
          title: Location
        msg:
          type: string
          title: Message
        type:
          type: string
          title: Error Type
        input:
          title: Input
        ctx:
          type: object
          title: Context
      type: object
      required:
      - loc
      - msg
      - type
      title: ValidationError
    WindowInfo:
      properties:
        capacity:
          type: integer
          title: Capacity
          description: T, the checkpoint's window
        frames:
          type: integer
          title: Frames
          description: frames held now
        complete:
          type: boolean
          title: Complete
          description: frames == capacity
      type: object
      required:
      - capacity
      - frames
      - complete
      title: WindowInfo
  securitySchemes:
    APIKeyHeader:
      type: apiKey
      description: one of the keys of CURVE_API_KEYS or CURVE_API_KEY_FILE (when set)
      in: header
      name: X-API-Key
    HTTPBearer:
      type: http
      description: one of the keys of CURVE_API_KEYS or CURVE_API_KEY_FILE (when set)
      scheme: bearer
tags:
- name: sessions
  description: 'Rolling-window sessions, one per client stream. In the terms of Triton''s sequence extension:
    `session_id` is the sequence id, the first frame starts the sequence, `DELETE` ends it, `CURVE_SESSION_TTL_S`
    is the idle timeout.'
- name: predict
  description: Stateless prediction over a window.
- name: model
  description: The served checkpoint.
- name: health
  description: Liveness and readiness probes.
- name: metrics
  description: Prometheus exposition.
- name: oip
  description: Open Inference Protocol (KServe / Triton v2) health and model metadata.
